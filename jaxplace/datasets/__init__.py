"""Datasets shipped with jaxplace: ``mitlab`` (the MIT activity recognition data (Munguia Tapia, Intille and Larson, Pervasive 2004), subject 1)."""
