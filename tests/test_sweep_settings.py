"""Settings are checked before any work: one line naming the file (and line) and the field.

Each row is a settings file (or flags) the sweep must refuse with exit status 2, one line on
stderr containing the expected text, no results folder made and no optimisation started.
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
from pathlib import Path

import pytest

from graspd_jax import batching, sweep
from graspd_jax.optim import optimizer as optimize_module

HAND_NO_FINGERS = """<mujoco><worldbody><body name="palm"><freejoint/>
<geom type="box" size="0.04 0.01 0.05"/></body></worldbody></mujoco>"""
HAND_ONE_FINGER = """<mujoco><worldbody><body name="palm"><freejoint/>
<geom type="box" size="0.04 0.01 0.05"/>
<body name="finger" pos="0 0 0.06"><joint name="j1" type="hinge" axis="1 0 0" range="0 1.5"/>
<geom type="capsule" size="0.008 0.02"/></body></body></worldbody></mujoco>"""

# (file name, file text or None, extra flags, text the one-line message must contain)
CASES = [
    ("s.toml", "[optim]\nlr_joints = nan\n", [],
     "s.toml: [optim] lr_joints must be a finite number, got nan"),
    ("s.toml", "[optim]\nlr_forces = 0\n", [], "s.toml: [optim] lr_forces must be > 0, got 0.0"),
    ("s.toml", "[optim]\nlr_rotation = -0.01\n", [],
     "s.toml: [optim] lr_rotation must be > 0, got -0.01"),
    ("s.toml", "[optim]\nsteps = -5\n", [], "s.toml: [optim] steps must be >= 1, got -5"),
    ("s.toml", "[optim]\nchunk = 0\n", [], "s.toml: [optim] chunk must be >= 1, got 0"),
    ("s.toml", '[optim]\nsteps = "many"\n', [],
     "s.toml: [optim] steps must be an integer, got str 'many'"),
    ("s.toml", "[object]\nresolution = 10000\n", [],
     "s.toml: [object] resolution must be in [8, 256], got 10000"),
    ("s.toml", "[object]\nresolution = 1\n", [],
     "s.toml: [object] resolution must be in [8, 256], got 1"),
    (None, None, ["--resolution", "10000"],
     "command line: [object] resolution must be in [8, 256], got 10000"),
    ("s.toml", "[weights]\nguide = -1\n", [], "s.toml: [weights] guide must be >= 0, got -1.0"),
    ("s.toml", '[evaluate]\nfriction_mu = "high"\n', [],
     "s.toml: [evaluate] friction_mu must be a finite number, got str 'high'"),
    ("s.toml", '[evaluate]\nsimulate = "yes"\n', [],
     "s.toml: [evaluate] simulate must be true/false, got str 'yes'"),
    ("s.toml", "[evaluate]\nmax_contacts = 0\n", [],
     "s.toml: [evaluate] max_contacts must be >= 1, got 0"),
    ("s.toml", '[evaluate]\nbackend = "gpu"\n', [],
     "s.toml: EvalConfig.backend='gpu': expected one of ('rollout', 'process')"),
    ("s.toml", "[evaluate]\nno_such_setting = 1\n", [],
     "s.toml: [evaluate] unknown setting 'no_such_setting' in EvalConfig"),
    ("s.toml", "[sweep]\ngrasps = 0\n", [], "s.toml: [sweep] grasps must be >= 1, got 0"),
    ("s.toml", "[sweep]\nseed = 1.5\n", [], "s.toml: [sweep] seed must be an integer, got float"),
    ("s.toml", "[sweep]\nscale = -1\n", [], "s.toml: [sweep] scale must be > 0, got -1.0"),
    ("s.toml", "[sweep]\nsize = [0.1, -0.2]\n", [],
     "s.toml: [sweep] size must be positive diagonals, got [0.1, -0.2]"),
    ("s.toml", "[sweep]\ngraps = 3\n", [], "s.toml: [sweep] unknown setting 'graps'"),
    ("s.toml", "[sweep]\ncandidates = 0\n", [],
     "s.toml: [sweep] candidates must be >= 1, got 0"),
    ("s.toml", "[sweep]\nuntil_tier = 2\n", [],
     "s.toml: [sweep] until_tier must be in [0, 1], got 2"),
    ("s.toml", "[optim]\nsteps = 5\nsteps 6\n", [], "s.toml:3: TOML syntax error: Expected '='"),
    ("s.yaml", "optim:\n  steps: [1, 2\n", [], "s.yaml:3: YAML syntax error: expected ','"),
    ("s.yaml", "optim:\n  steps: 0\n", [], "s.yaml: [optim] steps must be >= 1, got 0"),
    ("s.ini", "steps = 3\n", [], "s.ini: settings file must be .toml, .yaml or .yml"),
    ("nohand.xml", HAND_NO_FINGERS, ["--hand"], "nohand.xml: not a hand: no finger joints"),
    ("missing.xml", None, ["--hand"], "missing.xml: no such MJCF file"),
]


@pytest.mark.parametrize("name,text,flags,expected", CASES,
                         ids=[c[3].split(": ", 1)[-1][:40] for c in CASES])
def test_bad_settings_stop_before_any_work(name, text, flags, expected, tmp_path, monkeypatch):
    (tmp_path / "in").mkdir()
    (tmp_path / "in" / "cube.obj").write_text("v 0 0 0\n")
    out = tmp_path / "out"
    argv = [str(tmp_path / "in"), "--out", str(out), "--grasps", "2", "--steps", "4",
            "--no-simulate"]
    if name is not None:
        path = tmp_path / name
        if text is not None:
            path.write_text(text)
        argv += [*flags, str(path)] if flags == ["--hand"] else ["--config", str(path), *flags]
    else:
        argv += flags

    def no_optimisation(*a, **k):
        raise AssertionError("optimisation started")

    monkeypatch.setattr(batching, "optimize_in_batches", no_optimisation)
    traces = optimize_module.TRACE_COUNT
    err = io.StringIO()
    with pytest.raises(SystemExit) as e, contextlib.redirect_stderr(err), \
            contextlib.redirect_stdout(io.StringIO()):
        sweep.main(argv)
    lines = err.getvalue().splitlines()
    assert e.value.code == 2
    assert len(lines) == 1, lines
    assert expected in lines[0], lines[0]
    assert not out.exists()  # nothing written, nothing optimised
    assert optimize_module.TRACE_COUNT == traces


def test_grasp_points_of_the_bundled_hand_load():
    from graspd_jax.config import Config
    from graspd_jax.hand import load_hand

    hand = load_hand()
    sweep.check_hand(hand, Config.liu2020())  # grasp points on: does not raise
    assert Path(hand.path).name == "shadow_hand.xml"


def test_clear_cache_flag_empties_the_cache(tmp_path, monkeypatch, capsys):
    """`--clear-cache` removes the cached entries under $GRASPD_JAX_CACHE, nothing else."""
    from graspd_jax import cache as cache_lib
    from graspd_jax import sweep

    monkeypatch.setenv(cache_lib.CACHE_ENV_VAR, str(tmp_path))
    for kind in cache_lib.KINDS:
        (tmp_path / kind).mkdir()
        (tmp_path / kind / f"entry{cache_lib.SUFFIX}").write_bytes(b"x")
    (tmp_path / "keep.txt").write_text("mine")
    assert cache_lib.cache_info(tmp_path)["entries"] == len(cache_lib.KINDS)
    assert sweep.main(["--clear-cache"]) == 0
    assert f"removed {len(cache_lib.KINDS)} cache entries" in capsys.readouterr().out
    assert cache_lib.cache_info(tmp_path)["entries"] == 0
    assert (tmp_path / "keep.txt").read_text() == "mine"


@pytest.mark.parametrize("field,flag,default,other,in_file,flag_back", [
    ("until_tier", "--until-tier", 0, 1, "1", "0"),
    ("min_score", "--min-score", 0.05, 0.0, "0.2", "0.1"),
])
def test_round_rule_from_flag_and_file_and_in_the_fingerprint_only_when_not_default(
        tmp_path, field, flag, default, other, in_file, flag_back):
    """``--until-tier`` / ``[sweep] until_tier`` and ``--min-score`` / ``[sweep] min_score``
    reach the settings (the flag wins); the default leaves the settings' JSON, and so earlier
    folders' fingerprints, as they were; without the closing screen they leave it too."""
    import types

    from graspd_jax.sweep.cli import build_parser
    from graspd_jax.sweep.settings import fingerprint, settings_dict, settings_from_args

    hand = types.SimpleNamespace(path="hand.xml", sha256="0" * 64)
    parse = build_parser().parse_args
    base = settings_from_args(parse(["--bundled", "--out", "o"]))
    assert getattr(base, field) == default and field not in settings_dict(base, hand)["sweep"]
    one = settings_from_args(parse(["--bundled", "--out", "o", flag, str(other)]))
    assert getattr(one, field) == other and settings_dict(one, hand)["sweep"][field] == other
    assert fingerprint(one, hand) != fingerprint(base, hand)
    cfg = tmp_path / "s.toml"
    cfg.write_text(f"[sweep]\n{field} = {in_file}\n")
    assert getattr(settings_from_args(parse(["--bundled", "--out", "o", "--config", str(cfg)])),
                   field) == type(default)(in_file)
    assert getattr(settings_from_args(parse(["--bundled", "--out", "o", "--config", str(cfg),
                                             flag, flag_back])), field) == type(default)(flag_back)
    score = settings_from_args(parse(["--bundled", "--out", "o", flag, str(other),
                                      "--screen", "score"]))
    assert field not in settings_dict(score, hand)["sweep"]  # no rounds: no effect


def test_the_screens_rules_are_in_the_fingerprint_with_the_closing_screen_only(monkeypatch):
    """Another ``screening.RULES_VERSION`` gives another fingerprint to a closing-screen sweep
    (its kept grasps can differ), the same to a ``--screen score`` one."""
    import types

    from graspd_jax.evaluate import screening
    from graspd_jax.sweep.cli import build_parser
    from graspd_jax.sweep.settings import fingerprint, settings_from_args

    hand = types.SimpleNamespace(path="hand.xml", sha256="0" * 64)
    parse = build_parser().parse_args
    closing = settings_from_args(parse(["--bundled", "--out", "o", "--screen", "closing"]))
    score = settings_from_args(parse(["--bundled", "--out", "o", "--screen", "score"]))
    before = fingerprint(closing, hand), fingerprint(score, hand)
    monkeypatch.setattr(screening, "RULES_VERSION", screening.RULES_VERSION + 1)
    assert fingerprint(closing, hand) != before[0]
    assert fingerprint(score, hand) == before[1]


def test_min_score_is_the_screens_and_outside_0_1_is_refused(tmp_path, capsys):
    """The sweep's default floor is ``screening.MIN_SCORE``; 1.5 in the file or NaN on the
    command line is refused in one line."""
    from graspd_jax.evaluate import screening
    from graspd_jax.sweep.cli import build_parser
    from graspd_jax.sweep.settings import DEFAULT_MIN_SCORE, SettingsError, settings_from_args

    assert DEFAULT_MIN_SCORE == screening.MIN_SCORE == 0.05
    parse = build_parser().parse_args
    cfg = tmp_path / "s.toml"
    cfg.write_text("[sweep]\nmin_score = 1.5\n")
    with pytest.raises(SettingsError, match=r"s.toml: \[sweep\] min_score must be"):
        settings_from_args(parse(["--bundled", "--out", "o", "--config", str(cfg)]))
    with pytest.raises(SystemExit):
        parse(["--bundled", "--out", "o", "--min-score", "nan"])
    assert "expected a number in [0, 1], got 'nan'" in capsys.readouterr().err


def test_collision_every_flag_sets_both_stages_and_the_fingerprint_only_when_not_1(monkeypatch):
    """``--collision-every K`` reaches `optim.collision_every` and `final.collision_every` (so
    the final stage's Config); at its default 1 the fingerprint is the one the settings had
    before the field existed (their JSON without it), another K gives another one."""
    import types

    from graspd_jax.sweep import settings as settings_lib
    from graspd_jax.sweep.cli import build_parser

    hand = types.SimpleNamespace(path="hand.xml", sha256="0" * 64)
    parse = build_parser().parse_args
    base = settings_lib.settings_from_args(parse(["--bundled", "--out", "o"]))
    four = settings_lib.settings_from_args(parse(["--bundled", "--out", "o",
                                                  "--collision-every", "4"]))
    one = settings_lib.settings_from_args(parse(["--bundled", "--out", "o",
                                                 "--collision-every", "1"]))
    assert base.config.optim.collision_every == 1 and base.config.final.collision_every == 1
    assert four.config.optim.collision_every == 4
    assert four.config.final_stage().optim.collision_every == 4
    now = settings_lib.fingerprint(base, hand)
    assert settings_lib.fingerprint(one, hand) == now != settings_lib.fingerprint(four, hand)
    old = settings_lib.settings_dict(base, hand)
    for section in ("optim", "final"):
        del old["optimizer"][section]["collision_every"]
    # optim.held_terms: all three (the only choice before the field) keep the fingerprint;
    # another choice changes it where something is held (K > 1), not at K = 1
    def held(s, terms):
        return dataclasses.replace(s, config=s.config.replace(optim={"held_terms": terms}))

    self_only = ["self_collision"]
    four_fp = settings_lib.fingerprint(four, hand)
    assert settings_lib.fingerprint(held(four, self_only), hand) != four_fp
    assert settings_lib.fingerprint(held(one, self_only), hand) == now
    flags = settings_lib.settings_from_args(parse(["--bundled", "--out", "o",
                                                   "--collision-every", "4", "--select-every",
                                                   "4", "--held-terms", "self_collision"]))
    assert flags.config.optim.held_terms == ("self_collision",)
    assert flags.config.final_stage().optim.select_every == flags.config.optim.select_every == 4
    with pytest.raises(settings_lib.SettingsError, match="command line: .*held_terms.*'task'"):
        settings_lib.settings_from_args(parse(["--bundled", "--out", "o", "--held-terms",
                                               "self_collision,task"]))
    # optim / final select_every: left out at 1 (the only setting before the fields)
    sel = dataclasses.replace(four, config=four.config.replace(optim={"select_every": 4}))
    assert settings_lib.fingerprint(sel, hand) != four_fp
    four_old = settings_lib.settings_dict(four, hand)
    del four_old["optimizer"]["optim"]["held_terms"]
    for section in ("optim", "final"):
        del four_old["optimizer"][section]["select_every"]
        del old["optimizer"][section]["select_every"]
    monkeypatch.setattr(settings_lib, "settings_dict", lambda s, h: old)
    assert settings_lib.fingerprint(base, hand) == now
    monkeypatch.setattr(settings_lib, "settings_dict", lambda s, h: four_old)
    assert settings_lib.fingerprint(four, hand) == four_fp
