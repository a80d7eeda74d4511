"""Tests of ``jaxplace.cli``."""
