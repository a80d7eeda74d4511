"""Property tests of the readers every input goes through (``formats.files.decode_text``,
``formats.jsonio.loads``, ``formats.yamlio.loads``, ``formats.tables.parse_rows``) and the
robot map file's checks (``formats.nav2.parse_map_info``):
any bytes, and documents mutated from valid ones, are either read or refused with an
``InputError`` (the CLI's one-line error, exit status 2), never another exception.

hypothesis runs derandomised (the same examples on every run, so a failure reproduces),
``EXAMPLES`` examples per reader, each within ``DEADLINE_MS``.
"""

from __future__ import annotations

import json

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from jaxplace.base.errors import InputError
from jaxplace.evaluation.sweep import config as sweep_config
from jaxplace.formats import jsonio, nav2, tables, yamlio
from jaxplace.formats.files import UTF8_BOM, decode_text
from tests.fixtures import ROOT

EXAMPLES = 300
DEADLINE_MS = 500
PROPERTY = settings(
    max_examples=EXAMPLES,
    deadline=DEADLINE_MS,
    derandomize=True,
    database=None,
    suppress_health_check=[HealthCheck.too_slow],
)

ENV_JSON = (ROOT / "examples" / "own_home" / "home.json").read_bytes()
SWEEP_YAML = (ROOT / "examples" / "sweep.yaml").read_bytes()
LOG_CSV = (ROOT / "examples" / "own_home" / "log.csv").read_bytes()
MAP_YAML = (ROOT / "examples" / "robot" / "map.yaml").read_bytes()

#: Pieces a hostile or broken file is made of: JSON/YAML syntax, huge and odd numbers,
#: aliases, byte-order marks, bytes that are not UTF-8, quotes that never close.
PIECES = [
    b"{", b"}", b"[", b"]", b",", b":", b'"', b"'", b"\n", b"\\", b"-", b"&a ", b"*a", b"<<: ", b"!!python/object ",
    b"1" + b"0" * 400, b"9" * 5000, b"1e999", b"NaN", b"-Infinity", b"null", b"true", b"\x00", b"\xff", b"\xc3",
    UTF8_BOM, b"\xff\xfe", b'"seed": 1, "seed": 2', b"seed: 1\nseed: 2\n", b"[" * 200, b"," * 50, b"#", b"\r\n",
]  # fmt: skip


def mutated(base: bytes):
    """``base`` with a slice replaced by a few pieces or random bytes."""
    piece = st.one_of(st.sampled_from(PIECES), st.binary(max_size=8))
    return st.tuples(st.integers(0, len(base)), st.integers(0, 40), st.lists(piece, max_size=4)).map(
        lambda t: base[: t[0]] + b"".join(t[2]) + base[t[0] + t[1] :]
    )


def read_or_refuse(read, data: bytes):
    try:
        return read(data)
    except InputError as e:
        assert str(e) and "\n" not in str(e)
        return None


def json_of(data: bytes):
    return jsonio.loads(decode_text(data, "f.json"), "f.json")


def yaml_of(data: bytes, tmp_path):
    path = tmp_path / "config.yaml"
    path.write_bytes(data)
    return sweep_config.read_config(path)


def csv_of(data: bytes):
    return tables.parse_rows(decode_text(data, "f.csv"), "f.csv")


@PROPERTY
@given(st.one_of(mutated(ENV_JSON), st.binary(max_size=200)))
def test_json_is_read_or_refused(data):
    value = read_or_refuse(json_of, data)
    if value is not None:
        json.dumps(value)  # what is read is plain JSON data (dicts, lists, str, float, int, bool, None)


@PROPERTY
@given(st.one_of(mutated(SWEEP_YAML), st.binary(max_size=200)))
def test_yaml_is_read_or_refused(tmp_path_factory, data):
    read_or_refuse(lambda d: yaml_of(d, tmp_path_factory.mktemp("y")), data)


def map_of(data: bytes):
    return nav2.parse_map_info(yamlio.loads(decode_text(data, "map.yaml"), "map.yaml"), "map.yaml")


@PROPERTY
@given(st.one_of(mutated(MAP_YAML), st.binary(max_size=200)))
def test_a_robot_map_file_is_read_or_refused(data):
    info = read_or_refuse(map_of, data)
    if info is not None:
        assert 0 <= info.free_thresh < info.occupied_thresh <= 1 and info.mode in nav2.MODES


@PROPERTY
@given(st.one_of(mutated(LOG_CSV), st.binary(max_size=200)))
def test_csv_is_read_or_refused(data):
    rows = read_or_refuse(csv_of, data)
    if rows is not None:
        assert all(set(r) == set(rows.header) for _, r in rows.rows)


@pytest.mark.parametrize("read", [json_of, csv_of], ids=["json", "csv"])
def test_a_byte_order_mark_changes_nothing(read):
    base = {json_of: ENV_JSON, csv_of: LOG_CSV}[read]
    assert read(UTF8_BOM + base) == read(base)
