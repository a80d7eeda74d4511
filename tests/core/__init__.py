"""Tests of ``jaxplace.core``."""
