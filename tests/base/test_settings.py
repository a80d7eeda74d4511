"""Every table derived from the one declaration of the settings (``base.settings.SETTINGS``)
agrees with it: the pytrees' fields and defaults, ``--set``, the sweep's grouping, a
scenario's ``params`` keys and bounds, ``TUNED`` and docs/settings.md."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from jaxplace.base import settings as declared
from jaxplace.base.errors import InputError, Where
from jaxplace.base.settings import SETTINGS
from jaxplace.core.params import FieldConfig, Params
from jaxplace.evaluation import inputs, sweep, tune
from jaxplace.formats import scenario
from jaxplace.robot.perception import PerceptionSettings
from jaxplace.sim import settings as sim_settings
from jaxplace.sim.settings import Protocol, Sampling, SimParams, SimStatic

DOCS = Path(__file__).resolve().parents[2] / "docs" / "settings.md"


def test_every_setting_has_a_known_group_kind_type_and_a_default_in_range():
    for key, s in SETTINGS.items():
        assert s.group in declared.GROUPS and s.kind in declared.KINDS, key
        assert s.type in (float, int) and s.doc and "\n" not in s.doc, key
        if s.default is None:
            assert s.optional, key
        else:
            declared.check(key, s.default)  # the default is a valid value


@pytest.mark.parametrize(
    "cls, group",
    [(Params, "planner"), (FieldConfig, "fields"), (SimParams, "sim"), (Sampling, "sampling"), (PerceptionSettings, "perception")],
)
def test_the_pytrees_are_the_declared_groups(cls, group):
    assert cls._fields == declared.keys(group)
    assert cls()._asdict() == declared.defaults(group)


def test_static_settings_are_simstatic_fields_with_the_declared_defaults():
    static = declared.defaults("static")
    assert Protocol().max_time == pytest.approx(static.pop("max_time"))
    for key, default in static.items():
        assert getattr(SimStatic(), key) == default, key
    assert sim_settings.protocol().static == SimStatic()


def test_set_takes_exactly_the_declared_keys_with_the_declared_ranges():
    closed_loop = {k: s for k, s in SETTINGS.items() if s.group in declared.CLOSED_LOOP_GROUPS}
    assert sim_settings.SETTINGS == closed_loop and set(Protocol().to_dict()) == set(closed_loop)
    assert set(sim_settings.OPTIONAL) == {k for k, s in closed_loop.items() if s.optional}
    for key in set(SETTINGS) - set(closed_loop):  # the robot's settings are not the closed loop's
        with pytest.raises(InputError, match="--set"):
            inputs.overrides([f"{key}={SETTINGS[key].default}"])
    for key, s in closed_loop.items():
        if s.default is not None:
            assert inputs.overrides([f"{key}={s.default}"]) == {key: s.default}
        if s.low is not None:
            bad = s.low if s.low_open else s.low - max(1.0, abs(s.low))
            with pytest.raises(InputError, match=f"--set {key}"):
                inputs.overrides([f"{key}={bad}"])
        if s.high is not None:
            with pytest.raises(InputError, match=f"--set {key}"):
                inputs.overrides([f"{key}={s.high * 2 + 1}"])
    with pytest.raises(InputError, match="--set"):
        inputs.overrides(["not_a_setting=1"])


def test_the_sweep_groups_by_the_declared_kind():
    for key, s in sim_settings.SETTINGS.items():
        assert sweep.kind(key) == s.kind
    dynamic = {k for k in sim_settings.SETTINGS if sweep.kind(k) == "dynamic"}
    assert dynamic == (set(Params._fields) | set(SimParams._fields)) - {"f_update"}


def test_scenario_params_take_the_declared_keys_and_bounds():
    assert scenario.PARAMS_KEYS == Params._fields + FieldConfig._fields + ("n_max",)
    for key in scenario.PARAMS_KEYS:
        s = SETTINGS[key]
        default = 2 if key == "n_max" else (0.25 if s.default is None else s.default)
        assert scenario.parse_params({key: default}, Where(file="f.json"))  # accepted
        for bad in ([s.low] if s.low_open else [s.low - 1]) + ([s.high * 2 + 1] if s.high is not None else []):
            with pytest.raises(ValueError) as want:
                declared.check(key, bad)
            with pytest.raises(InputError) as got:
                scenario.parse_params({key: bad}, Where(file="f.json"))
            assert got.value.field == key and str(want.value).partition(": ")[2] in str(got.value)


def test_tuned_is_derived_and_in_range():
    assert tune.TUNED == {k: s.tuned.transform for k, s in SETTINGS.items() if s.tuned}
    assert list(tune.RANDOM_BOX) == list(tune.TUNED)
    defaults = tune.default_values(0.25)
    for key, value in defaults.items():
        declared.check(key, value)
        low, high, how = tune.RANDOM_BOX[key]
        assert low < high and how in ("lin", "log") and (how == "lin" or low > 0)
    back = tune.host_values(tune.decode(tune.encode(defaults)))
    assert all(math.isclose(back[k], defaults[k], rel_tol=1e-5, abs_tol=1e-6) for k in defaults)


def test_the_docs_table_is_generated_from_the_declaration():
    text = DOCS.read_text()
    assert declared.markdown_table() in text, "docs/settings.md: rerun jaxplace.base.settings.markdown_table()"
    for key in SETTINGS:
        assert f"| `{key}` |" in text


def test_the_checks_see_a_disagreement(monkeypatch):
    """The table-driven checks fail when a derived table leaves the declaration."""
    monkeypatch.setitem(SETTINGS, "eps_a", SETTINGS["eps_a"]._replace(high=5.0))
    with pytest.raises(AssertionError):
        test_the_docs_table_is_generated_from_the_declaration()
    with pytest.raises(ValueError):
        declared.check("eps_a", 6.0)
