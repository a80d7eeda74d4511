"""Layer 0: what every other layer stands on.

``errors`` (input errors naming the file and field), ``grid`` (the grid topology and
SPEC 2's step rule), ``frame`` (a grid's place in a robot's metric map frame), ``padding`` (static shapes for inputs of different sizes),
``devices`` (a batch axis sharded over devices and processes), ``batching`` (the one
batch runner: padded calls, run, sharded and scattered back), ``entry`` (public
functions compiled when called plainly), ``memo`` (results of deterministic host stages
kept by the content of their inputs).
"""
