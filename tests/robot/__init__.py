"""Tests of ``jaxplace.robot``."""
