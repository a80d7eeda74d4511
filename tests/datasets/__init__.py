"""Tests of ``jaxplace.datasets``."""
