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
first that differs, and ``check_homes`` one whose objects are not those of every
home of a run, naming each that differs. Every term of the format is object-level
(the class-level structure is SPEC's ``I``, which each home brings itself), so no
term of a file transfers to another home. Every number must be finite and within
float32's range.

A model as used (``ModelFile``: ``read`` for a file, ``parse_inline`` for the object
of a scenario's ``next_model`` key, ``given`` for a ``NextObject`` built in Python)
carries where it came from and its digest (``digest``: the SHA-256 of its JSON in
canonical form, the same for a file and for the same object inline), which every
output that plans with it records (``record``).
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import NamedTuple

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
        "objects": [{"name": name, "class": cls} for name, cls in objects_of(env)],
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


class ModelFile(NamedTuple):
    """A next-object model as used: what it is and where it came from."""

    path: str | None  # the file it was read from; None: inline in a scenario file, or given in Python
    source: str  # how errors and records name it: the path, "FILE scenario N (inline)", "<given in Python>"
    sha256: str  # ``digest`` of its JSON (module doc)
    header: dict  # "environment", "objects" [(name, class)] (None: given in Python, not tied by name), "fit"
    model: object  # core.next_object.NextObject (its home's K objects, unpadded)

    def for_environment(self, env, num_objects: int | None = None):
        """The model for ``env`` (padded to ``num_objects``, default its own), or
        ``InputError`` naming where the model came from if ``env`` is not its home."""
        return for_environment(self.header, self.model, env, Where(file=self.source), num_objects)


def digest(obj) -> str:
    """The SHA-256 of a model's JSON object in canonical form (keys sorted, no spaces):
    the same for a file and for the same object inline in a scenario file."""
    text = json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(text.encode()).hexdigest()


def read(path) -> ModelFile:
    """A model file (module doc) as a ``ModelFile``; ``InputError`` naming the file and field."""
    path = Path(path)
    obj = read_json(path)
    header, nxt = parse(obj, Where(file=str(path)))
    return ModelFile(str(path), str(path), digest(obj), header, nxt)


def parse_inline(obj, where: Where, source: str) -> ModelFile:
    """The model object of a scenario's ``next_model`` key (the file's content inline)."""
    header, nxt = parse(obj, where)
    return ModelFile(None, source, digest(obj), header, nxt)


def given(nxt, source: str = "<given in Python>") -> ModelFile:
    """A ``NextObject`` built in Python, unpadded (``K x K`` residual): not tied to
    objects by name, so only its number of objects is checked against a home. Its
    digest is of the file ``to_json`` would write for it, without names."""
    k = int(np.asarray(nxt.residual).shape[0])
    cut = lambda x: None if x is None else np.asarray(x, np.float64).round(7).tolist()  # noqa: E731
    obj = {
        "residual": cut(nxt.residual),
        "second": cut(nxt.second),
        "clock_bins": 0 if nxt.clock is None else int(np.asarray(nxt.clock).shape[0]),
        "clock": cut(nxt.clock),
    }
    f32 = lambda x: None if x is None else np.asarray(x, np.float32)  # noqa: E731
    model = type(nxt)(f32(nxt.residual), f32(nxt.second), f32(nxt.clock))
    header = {"environment": None, "objects": None, "fit": {}, "num_objects": k}
    return ModelFile(None, source, digest(obj), header, model)


def record(f: ModelFile) -> dict:
    """How an output records the model it planned with."""
    m = f.model
    return {
        "path": f.path,
        "source": f.source,
        "sha256": f.sha256,
        "environment": f.header["environment"],
        "objects": int(np.asarray(m.residual).shape[0]),
        "terms": {
            "residual": True,
            "second": m.second is not None,
            "clock_bins": 0 if m.clock is None else int(np.asarray(m.clock).shape[0]),
        },
        "fit": f.header.get("fit", {}),
    }


def objects_of(env) -> list[tuple[str, str]]:
    """``(name, class)`` of each object of ``env``, as a model file lists them."""
    return [(env.obj_name[i] if env.obj_name else "", CLASSES[int(c)]) for i, c in enumerate(env.obj_class)]


def mismatch(header: dict, env) -> tuple[str | None, str] | None:
    """Why a model of ``header`` is not ``env``'s: ``(field, reason)``, ``None`` if it is."""
    have, want = objects_of(env), header["objects"]
    fitted = "given in Python" if header["environment"] is None else f"fitted on {header['environment']!r}"
    if want is None:  # given in Python: only the number of objects can be checked
        k = header["num_objects"]
        return None if k == len(have) else (None, f"{fitted} for {k} objects; environment {env.name!r} has {len(have)}")
    if len(want) != len(have):
        return None, f"{fitted} with {len(want)} objects; environment {env.name!r} has {len(have)}"
    for i, (a, b) in enumerate(zip(want, have)):
        if a != b:
            return f"objects[{i}]", f"is {a[0]!r} ({a[1]}) in the model {fitted} but {b[0]!r} ({b[1]}) in environment {env.name!r}"
    return None


#: What every refusal of a model for another home ends with.
BELONGS = "(an object-level model belongs to its home)"


def for_environment(header: dict, nxt, env, where: Where, num_objects: int | None = None):
    """``nxt`` for ``env`` (padded to ``num_objects``), or ``InputError`` if the file's
    objects are not the environment's: the residual is tied to its home's objects."""
    from jaxplace.core.next_object import pad

    bad = mismatch(header, env)
    if bad is not None:
        field, reason = bad
        raise (where if field is None else where.at(field)).error(f"{reason} {BELONGS}")
    return pad(nxt, env.num_objects if num_objects is None else num_objects)


def check_homes(f: ModelFile, envs, where: Where) -> None:
    """``InputError`` (one line) naming every environment of ``envs`` whose objects are
    not the model's: a run of several homes takes a model only if it is each one's."""
    bad = [(env, mismatch(f.header, env)) for env in envs]
    bad = [(env, b) for env, b in bad if b is not None]
    if not bad:
        return
    if len(bad) == 1 and len(envs) == 1:
        field, reason = bad[0][1]
        raise (where if field is None else where.at(field)).error(f"{reason} {BELONGS}")
    names = ", ".join(repr(env.name) for env, _ in bad)
    field, reason = bad[0][1]
    first = reason if field is None else f"{field} {reason}"
    raise where.error(
        f"not the model of {len(bad)} of the {len(envs)} environments ({names}); {bad[0][0].name!r}: {first} {BELONGS}"
    )


def write(path, nxt, env, fit: dict | None = None) -> None:
    from jaxplace.formats.files import write_file

    write_file(path, dumps(to_json(nxt, env, fit)))


__all__ = [
    "BELONGS",
    "FORMAT",
    "KEYS",
    "MAX_OBJECTS",
    "VERSION",
    "ModelFile",
    "check_homes",
    "digest",
    "dumps",
    "for_environment",
    "given",
    "load",
    "mismatch",
    "objects_of",
    "parse",
    "parse_inline",
    "read",
    "record",
    "to_json",
    "write",
]
