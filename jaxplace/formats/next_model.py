"""Next-object model files: a fitted ``core.next_object.NextObject`` for one home.

Format (JSON, written by ``jaxplace tune --next ...`` as ``next_model.json`` and
named by its ``params.json``'s ``next_model`` key)::

    {
      "format": "jaxplace next-object model",
      "version": 1,
      "environment": "mitlab1",                 # the home it was fitted on
      "objects": [{"name": "...", "class": "cupboard"}, ...],   # its objects, in order
      "residual": [[...K numbers...], ...],     # R[j][i]: K x K logit terms
      "second": [[[...]]] or null,              # optional K x K x K (the object before the last)
      "clock_bins": 0, "clock": [[[...]]] or null,  # optional B x K x K (time of day)
      "fit": {...}                              # how it was fitted (kept, not used)
    }

The residual belongs to the objects of its home: ``for_environment`` refuses a file
whose objects (names and classes, in order) are not the environment's, naming the
first that differs. Every number must be finite and within float32's range.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from jaxplace.base.errors import Where
from jaxplace.core.interaction import CLASSES
from jaxplace.formats.jsonio import as_dict, as_list, as_str, check_keys, number, read_json, require

FORMAT = "jaxplace next-object model"
VERSION = 1
KEYS = ("format", "version", "environment", "objects", "residual", "second", "clock_bins", "clock", "fit")
#: Most objects a model holds (its second-order term has K^3 numbers).
MAX_OBJECTS = 256
MAX_CLOCK_BINS = 48


def to_json(nxt, env, fit: dict | None = None) -> dict:
    """The file's object for model ``nxt`` (a ``NextObject``, possibly padded) of ``env``."""
    k = env.num_objects

    def cut(x, axes):
        if x is None:
            return None
        a = np.asarray(x, np.float64)
        return a[tuple(slice(0, k) if i in axes else slice(None) for i in range(a.ndim))].round(7).tolist()

    return {
        "format": FORMAT,
        "version": VERSION,
        "environment": env.name,
        "objects": [
            {"name": (env.obj_name[i] if env.obj_name else ""), "class": CLASSES[int(c)]} for i, c in enumerate(env.obj_class)
        ],
        "residual": cut(nxt.residual, (0, 1)),
        "second": cut(nxt.second, (0, 1, 2)),
        "clock_bins": 0 if nxt.clock is None else int(np.asarray(nxt.clock).shape[0]),
        "clock": cut(nxt.clock, (1, 2)),
        "fit": fit or {},
    }


def dumps(obj: dict) -> str:
    return json.dumps(obj, indent=1) + "\n"


def _array(x, where: Where, shape: tuple[int, ...]) -> np.ndarray:
    rows = as_list(x, where)
    if len(rows) != shape[0]:
        raise where.error(f"must have {shape[0]} entries, got {len(rows)}")
    if len(shape) == 1:
        return np.array([number(v, where.at(i)) for i, v in enumerate(rows)], np.float32)
    return np.stack([_array(r, where.at(i), shape[1:]) for i, r in enumerate(rows)])


def parse(obj, where: Where) -> tuple[dict, object]:
    """``(header, NextObject)`` from a file's object; ``InputError`` naming the field."""
    from jaxplace.core.next_object import NextObject

    obj = as_dict(obj, where)
    check_keys(obj, KEYS, where)
    if require(obj, "format", where) != FORMAT:
        raise where.at("format").error(f"must be {FORMAT!r}")
    if number(require(obj, "version", where), where.at("version"), integer=True) != VERSION:
        raise where.at("version").error(f"must be {VERSION}")
    name = as_str(require(obj, "environment", where), where.at("environment"))
    wo = where.at("objects")
    objects = as_list(require(obj, "objects", where), wo, nonempty=True)
    if len(objects) > MAX_OBJECTS:
        raise wo.error(f"at most {MAX_OBJECTS} objects, got {len(objects)}")
    listed = []
    for i, o in enumerate(objects):
        wi = wo.at(i)
        o = as_dict(o, wi)
        check_keys(o, ("name", "class"), wi)
        cls = as_str(require(o, "class", wi), wi.at("class"))
        if cls not in CLASSES:
            raise wi.at("class").error(f"unknown class {cls!r}")
        listed.append((as_str(o.get("name", ""), wi.at("name")), cls))
    k = len(listed)
    residual = _array(require(obj, "residual", where), where.at("residual"), (k, k))
    second = None if obj.get("second") is None else _array(obj["second"], where.at("second"), (k, k, k))
    bins = number(obj.get("clock_bins", 0), where.at("clock_bins"), low=0, high=MAX_CLOCK_BINS, integer=True)
    clock = None
    if obj.get("clock") is not None:
        if bins < 1:
            raise where.at("clock_bins").error("must be >= 1 when 'clock' is given")
        clock = _array(obj["clock"], where.at("clock"), (bins, k, k))
    elif bins:
        raise where.at("clock").error(f"missing: clock_bins is {bins}")
    f32 = lambda x: None if x is None else np.asarray(x, np.float32)  # noqa: E731
    header = {"environment": name, "objects": listed, "fit": obj.get("fit", {})}
    return header, NextObject(f32(residual), f32(second), f32(clock))


def load(path) -> tuple[dict, object]:
    """A model file (module doc) as ``(header, NextObject)``."""
    path = Path(path)
    return parse(read_json(path), Where(file=str(path)))


def for_environment(header: dict, nxt, env, where: Where, num_objects: int | None = None):
    """``nxt`` for ``env`` (padded to ``num_objects``), or ``InputError`` if the file's
    objects are not the environment's: the residual is tied to its home's objects."""
    from jaxplace.core.next_object import pad

    have = [(env.obj_name[i] if env.obj_name else "", CLASSES[int(c)]) for i, c in enumerate(env.obj_class)]
    want = header["objects"]
    if len(want) != len(have):
        raise where.error(
            f"fitted on {header['environment']!r} with {len(want)} objects; environment {env.name!r} has {len(have)}"
            " (an object-level model belongs to its home)"
        )
    for i, (a, b) in enumerate(zip(want, have)):
        if a != b:
            raise where.at("objects").at(i).error(
                f"is {a[0]!r} ({a[1]}) in the model fitted on {header['environment']!r} but {b[0]!r} ({b[1]}) in "
                f"environment {env.name!r} (an object-level model belongs to its home)"
            )
    return pad(nxt, env.num_objects if num_objects is None else num_objects)


def write(path, nxt, env, fit: dict | None = None) -> None:
    from jaxplace.formats.files import write_file

    write_file(path, dumps(to_json(nxt, env, fit)))


__all__ = ["FORMAT", "KEYS", "MAX_OBJECTS", "VERSION", "dumps", "for_environment", "load", "parse", "to_json", "write"]
