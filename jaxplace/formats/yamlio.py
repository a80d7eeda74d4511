"""Reading YAML input files (sweep configs, robot map files), with errors that name
the file and the line (``errors.InputError``).

One reader for every YAML input: PyYAML's safe loader, with these changes:

* anchors and aliases (``&name``, ``*name``, hence ``<<`` merges) are refused where
  the parser meets them: a few lines of aliases of aliases ("billion laughs") stand
  for a document of a billion values, which any walk over it would take hours on;
* a key given twice in one mapping is an error, as in the JSON reader
  (``formats.jsonio``), not the last one silently kept;
* ``1e-3`` is a float, as in YAML 1.2 (YAML 1.1 wants ``1.0e-3``);
* an integer of more than ``jsonio.MAX_INT_DIGITS`` digits is read as infinity, as
  the JSON reader does (Python refuses to convert one of more than 4300 digits), so
  that the check of its field can name it.

The text is read by ``files.read_text`` (a regular file, at most ``max_bytes``,
UTF-8 with or without a byte-order mark). ``dumps`` writes YAML that this reader
reads back: PyYAML's safe dumper, keys in the order given, lists of scalars in flow
style (``[x, y]``), no anchors (every value is written where it stands).
"""

from __future__ import annotations

import functools
import re

from jaxplace.base.errors import InputError
from jaxplace.formats.files import read_text
from jaxplace.formats.jsonio import MAX_INT_DIGITS

#: Largest YAML input read by default (bytes): PyYAML reads about a megabyte a second.
MAX_BYTES = 4 * 1024 * 1024


@functools.cache
def _loader():
    """``(yaml, Loader)``: the module and the loader class of the module doc (PyYAML
    is imported on first use)."""
    import yaml

    class Loader(yaml.SafeLoader):
        """PyYAML's safe loader with the changes of ``formats.yamlio``'s module doc."""

        def compose_node(self, parent, index):
            event = self.peek_event()
            if isinstance(event, yaml.AliasEvent):
                what = f"alias *{event.anchor}"
            elif getattr(event, "anchor", None) is not None:
                what = f"anchor &{event.anchor}"
            else:
                return super().compose_node(parent, index)
            raise yaml.composer.ComposerError(
                None, None, f"{what}: YAML anchors and aliases are not allowed", event.start_mark
            )

        def construct_mapping(self, node, deep=False):
            seen = set()
            for key_node, _ in node.value:
                if not isinstance(key_node, yaml.ScalarNode):
                    continue
                key = (key_node.tag, key_node.value)
                if key in seen:
                    raise yaml.constructor.ConstructorError(
                        None, None, f"key {key_node.value!r} appears twice in one mapping", key_node.start_mark
                    )
                seen.add(key)
            return super().construct_mapping(node, deep)

        def construct_yaml_int(self, node):
            text = self.construct_scalar(node)
            if len(text.replace("_", "").lstrip("+-")) > MAX_INT_DIGITS:
                return float("-inf") if text.startswith("-") else float("inf")
            return super().construct_yaml_int(node)

    Loader.add_constructor("tag:yaml.org,2002:int", Loader.construct_yaml_int)
    Loader.add_implicit_resolver(
        "tag:yaml.org,2002:float",
        re.compile(r"^[-+]?(?:[0-9][0-9_]*)(?:\.[0-9_]*)?[eE][-+]?[0-9]+$"),
        list("-+0123456789"),
    )
    return yaml, Loader


def loads(text: str, file: str | None = None) -> object:
    """Parse YAML text (module doc). ``InputError`` naming ``file`` and the line otherwise."""
    yaml, loader = _loader()
    try:
        return yaml.load(text, Loader=loader)  # noqa: S506 (a SafeLoader subclass)
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        at = f" at line {mark.line + 1} column {mark.column + 1}" if mark is not None else ""
        what = getattr(e, "problem", None) or str(e).splitlines()[0]
        raise InputError(f"invalid YAML{at}: {what}", file=file) from None
    except RecursionError:
        raise InputError("YAML nested too deeply", file=file) from None


def read_yaml(path, *, max_bytes: int = MAX_BYTES) -> object:
    """The YAML of a file (module doc)."""
    return loads(read_text(path, max_bytes=max_bytes), str(path))


def dumps(obj) -> str:
    """``obj`` (dicts, lists, strings, numbers, booleans, ``None``) as YAML (module doc)."""
    import yaml

    class Dumper(yaml.SafeDumper):
        def ignore_aliases(self, data):
            return True

    return yaml.dump(obj, Dumper=Dumper, sort_keys=False, allow_unicode=True, default_flow_style=None, width=1000)


__all__ = ["MAX_BYTES", "dumps", "loads", "read_yaml"]
