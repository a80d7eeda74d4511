"""Datasets shipped with jaxplace: ``mitlab`` (MIT PlaceLab subject 1)."""
