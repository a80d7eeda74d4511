"""Tests of ``jaxplace.base``."""
