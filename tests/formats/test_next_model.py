"""Next-object model files (``formats.next_model``): written and read back to the same
model; a file of another home, or malformed, is refused naming the file and field; a
parameters file names its model (``next_model``); the digest is the same for a file
and its content inline; the example flat's model is what its script writes."""

from __future__ import annotations

import json

import numpy as np
import pytest

from jaxplace.base.errors import InputError, Where
from jaxplace.core.next_object import NextObject
from jaxplace.envs import load_builtin
from jaxplace.evaluation import inputs
from jaxplace.formats import next_model


@pytest.fixture(scope="module")
def env():
    return load_builtin("apartment")


def model(k, rng=0, second=True, bins=3):
    g = np.random.default_rng(rng)
    return NextObject(
        g.normal(size=(k, k)).astype(np.float32),
        g.normal(size=(k, k, k)).astype(np.float32) if second else None,
        g.normal(size=(bins, k, k)).astype(np.float32) if bins else None,
    )


def test_a_model_file_round_trips(tmp_path, env):
    m = model(env.num_objects)
    path = tmp_path / "m.json"
    next_model.write(path, m, env, {"method": "counted"})
    header, back = next_model.load(path)
    assert header["environment"] == env.name and header["fit"] == {"method": "counted"}
    for a, b in zip(m, back):
        np.testing.assert_allclose(np.asarray(b), np.asarray(a), atol=1e-6)
    padded = next_model.for_environment(header, back, env, Where(file=str(path)), env.num_objects + 3)
    assert padded.residual.shape == (env.num_objects + 3,) * 2 and padded.clock.shape[0] == 3


def test_a_model_of_another_home_is_refused(tmp_path, env):
    other = load_builtin("home_0")
    path = tmp_path / "m.json"
    next_model.write(path, model(env.num_objects, second=False, bins=0), env)
    header, m = next_model.load(path)
    with pytest.raises(InputError, match="belongs to its home") as e:
        next_model.for_environment(header, m, other, Where(file=str(path)))
    assert str(path) in str(e.value)
    renamed = type(env)(**{**env.__dict__, "obj_name": ("sofa by the window",) + tuple(env.obj_name[1:])})
    with pytest.raises(InputError, match=r"objects\[0\].*'sofa by the window'"):
        next_model.for_environment(header, m, renamed, Where(file=str(path)))


@pytest.mark.parametrize(
    "change, field",
    [
        (lambda o: o.update(format="something else"), "format"),
        (lambda o: o.update(version=2), "version"),
        (lambda o: o["residual"].pop(), "residual"),
        (lambda o: o["residual"][2].__setitem__(1, "x"), "residual[2][1]"),
        (lambda o: o["residual"][0].__setitem__(0, 1e39), "residual[0][0]"),
        (lambda o: o.update(clock_bins=2), "clock"),
        (lambda o: o["objects"][1].update({"class": "spaceship"}), "objects[1].class"),
        (lambda o: o.update(extra=1), "extra"),
    ],
)
def test_a_malformed_model_file_is_refused_naming_the_field(tmp_path, env, change, field):
    obj = next_model.to_json(model(env.num_objects, second=False, bins=0), env)
    change(obj)
    path = tmp_path / "m.json"
    path.write_text(json.dumps(obj))
    with pytest.raises(InputError) as e:
        next_model.load(path)
    assert str(path) in str(e.value) and field in str(e.value)


def test_a_parameters_file_names_its_model(tmp_path, env):
    next_model.write(tmp_path / "next_model.json", model(env.num_objects, second=False, bins=0), env)
    (tmp_path / "params.json").write_text(json.dumps({"eps_a": 0.2, "next_model": "next_model.json"}))
    values, f = inputs.params_with_model(tmp_path / "params.json")
    assert values == {"eps_a": 0.2} and f.header["environment"] == env.name
    assert inputs.params_file(tmp_path / "params.json") == {"eps_a": 0.2}
    padded = inputs.next_model_for(f, [env, env], env.num_objects + 2)  # several homes, each its own: taken
    assert padded.residual.shape == (env.num_objects + 2,) * 2
    other = load_builtin("home_0")
    with pytest.raises(InputError, match=r"1 of the 3 environments \('home_0'\);.*belongs to its home"):
        inputs.next_model_for(f, [env, other, env], env.num_objects)
    (tmp_path / "params.json").write_text(json.dumps({"next_model": "missing.json"}))
    with pytest.raises(InputError, match="missing.json"):
        inputs.params_with_model(tmp_path / "params.json")


def test_the_digest_is_of_the_content_not_its_layout(tmp_path, env):
    """``read`` and ``parse_inline`` of the same content give one digest; another
    number gives another."""
    obj = next_model.to_json(model(env.num_objects, second=False, bins=0), env)
    (tmp_path / "m.json").write_text(json.dumps(obj, indent=4))
    f = next_model.read(tmp_path / "m.json")
    assert f.sha256 == next_model.parse_inline(obj, Where(), "inline").sha256 == next_model.digest(obj)
    obj["residual"][0][1] += 1.0
    assert next_model.digest(obj) != f.sha256


def test_the_example_flats_model_is_what_its_script_writes():
    """``examples/own_home/next_model.json`` (docs/next-object.md) is the counted model
    of the example log's training days, as ``experiments/make_example_next_model.py``
    writes it."""
    import runpy

    from tests.fixtures import ROOT

    script = runpy.run_path(str(ROOT / "experiments" / "make_example_next_model.py"))
    shipped = ROOT / "examples" / "own_home" / "next_model.json"
    assert shipped.read_text() == next_model.dumps(script["build"]())
    f = next_model.read(shipped)
    assert f.header["environment"] == "own_home" and f.header["fit"]["trajectories"] == 19
    assert np.abs(np.asarray(f.model.residual)).max() > 0.1  # the counts move it off SPEC's rows
