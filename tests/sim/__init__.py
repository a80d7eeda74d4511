"""Tests of ``jaxplace.sim``."""
