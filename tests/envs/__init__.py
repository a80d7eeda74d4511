"""Tests of ``jaxplace.envs``."""
