"""Config: presets, hashability (a static jit argument), files."""

import pytest

from graspd_jax.config import Config


def test_presets_and_hash():
    a, b = Config.graspd(), Config()
    assert a == b and hash(a) == hash(b)
    liu = Config.liu2020()
    assert liu.weights.q1 == 1.0 and liu.weights.coll == 1.0 and liu.weights.guide == 0.1
    assert liu.liu.alpha == 6.0 and liu.liu.beta == 8.0 and liu.liu.mu == 0.7
    assert liu.liu.num_directions == 64 and liu.weights.force_match == 0.0
    # Liu's objective has no fingertip terms; the Grasp'D preset opposes the thumb
    assert liu.weights.opposition == 0.0 and liu.weights.fingertips == 0.0
    assert liu.weights.antipodal == 0.0 and a.weights.antipodal == 30.0
    assert a.weights.opposition == 30.0
    with pytest.raises(ValueError, match="unknown preset"):
        Config.preset_named("nope")


def test_from_file_toml_and_yaml(tmp_path):
    t = tmp_path / "c.toml"
    t.write_text('preset = "liu2020"\n[optim]\nsteps = 123\n[contact]\nfriction = 1\n')
    c = Config.from_file(t)
    assert c.optim.steps == 123 and c.contact.friction == 1.0 and c.weights.q1 == 1.0
    y = tmp_path / "c.yaml"
    y.write_text("optim:\n  lr_joints: 0.1\n")
    assert Config.from_file(y).optim.lr_joints == 0.1
    bad = tmp_path / "bad.toml"
    bad.write_text("[optim]\nstepz = 3\n")
    with pytest.raises(ValueError, match="bad.toml.*stepz"):
        Config.from_file(bad)
    bad.write_text('[optim]\nsteps = "many"\n')
    with pytest.raises(ValueError, match="steps"):
        Config.from_file(bad)


def test_round_trip_dict():
    c = Config.liu2020().replace(optim={"steps": 7})
    assert Config.from_dict(c.to_dict()) == c


@pytest.mark.parametrize("section,field", [("hand", "self_collision_model"),
                                           ("execution", "squeeze_mode"),
                                           ("object", "geometry")])
def test_string_choices_are_validated(section, field):
    """A misspelt choice fails at validation, naming the field and the choices, instead of
    silently falling through to another branch."""
    with pytest.raises(ValueError, match=rf"\[{section}\] {field} must be one of"):
        Config().replace(**{section: {field: "nope"}}).validate()
    for ok in {"hand": ("spheres", "points"), "execution": ("planned", "mirror"),
               "object": ("union", "mesh", "parts")}[section]:
        Config().replace(**{section: {field: ok}}).validate()
