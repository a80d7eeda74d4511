"""Tests of ``jaxplace.evaluation``."""
