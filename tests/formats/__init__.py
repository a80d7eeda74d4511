"""Tests of ``jaxplace.formats``."""
