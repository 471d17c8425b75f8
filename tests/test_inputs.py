"""Scenario files load; bad input gets a typed error naming the field and value."""

import math

import numpy as np
import pytest

from jaxavoid import (
    Config,
    InvalidProblemError,
    ScenarioFileError,
    check_problem,
    load_room,
    load_scenario,
    make_leg,
    make_obstacles,
    make_problem,
    make_room,
    nlp,
    paper_scenarios,
)
from jaxavoid.world.scenario import PAPER_CASES, SCENARIO_DIR


def test_every_shipped_scenario_loads_and_validates():
    scenarios = paper_scenarios()
    assert [s.name for s in scenarios] == list(PAPER_CASES)
    for s in scenarios:
        p = s.problem()
        check_problem(p, s.config(25))
        check_problem(p, s.config(50))
        assert p.room.centers.shape[1] == 3
        assert s.tf_sched > 0 and len(s.obstacles) >= 1
    for path in SCENARIO_DIR.glob("**/*.toml"):
        if not {"rooms", "vehicles", "fleet"} & set(path.parts):
            load_scenario(path)


def test_obstacle_really_meets_the_scheduled_leg():
    for s in paper_scenarios():
        t = np.linspace(0.0, s.tf_sched, 400)
        uav = np.asarray(s.start) + (t / s.tf_sched)[:, None] * (
            np.asarray(s.end) - np.asarray(s.start)
        )
        gap = np.linalg.norm(uav - s.obstacles[0].position(t), axis=1)
        assert gap.min() < s.obstacles[0].d_safety, s.name


def _base(**kw):
    room = make_room([[5.0, 3.0, 1.0]], [[0.5, 0.5, 1.0]], clearance=0.2, h_max=3.0)
    leg = make_leg(kw.pop("start", [0.0, 0.0, 1.0]), kw.pop("end", [10.0, 0.0, 1.0]), 6.0)
    obstacles = kw.pop("obstacles", None)
    return make_problem(room, leg, v_max=kw.pop("v_max", 2.0), a_max=kw.pop("a_max", 1.0),
                        obstacles=obstacles)


@pytest.mark.parametrize(
    "problem, field",
    [
        (lambda: _base(end=[0.0, 0.0, 1.0]), "leg.end"),
        (lambda: _base(start=[5.0, 3.2, 1.0]), "leg.start"),
        (lambda: _base(end=[5.0, 2.4, 1.5]), "leg.end"),
        (lambda: _base(v_max=0.0), "limits.v_max"),
        (lambda: _base(a_max=-1.0), "limits.a_max"),
        (lambda: _base(start=[0.0, 0.0, 3.5]), "leg.start"),
        (lambda: _base(start=[0.0, math.nan, 1.0]), "leg.start"),
        (lambda: _base(v_max=math.inf), "limits.v_max"),
        (
            lambda: _base(obstacles=make_obstacles([np.array([[0.5], [0.0], [1.0]])], [1.0])),
            "leg.start",
        ),
        (
            lambda: _base(obstacles=make_obstacles([np.array([[9.6], [0.3], [1.0]])], [1.0])),
            "leg.end",
        ),
    ],
)
def test_bad_problem_gets_named_error(problem, field):
    with pytest.raises(InvalidProblemError) as err:
        check_problem(problem(), Config(nstep=25))
    assert err.value.field == field
    assert field in str(err.value)


def test_h_max_below_start_and_nstep_too_small():
    p = _base()
    with pytest.raises(InvalidProblemError, match="config.nstep"):
        check_problem(p, Config(nstep=5))
    p = p._replace(room=p.room._replace(h_max=np.float64(0.5)))
    with pytest.raises(InvalidProblemError, match="leg.start"):
        check_problem(p, Config(nstep=25))


def test_bad_config():
    with pytest.raises(InvalidProblemError, match="config.nstep"):
        Config(nstep=2)
    with pytest.raises(InvalidProblemError, match="config.prism_form"):
        Config(prism_form="nearest")


def test_room_file_errors_name_file_and_field(tmp_path):
    bad = tmp_path / "room.toml"
    bad.write_text('h_max = 2.5\n[[prism]]\nname = "x"\ncenter = [0, 0, 1]\nhalf = [1, -0.5, 1]\n')
    with pytest.raises(ScenarioFileError) as err:
        load_room(bad)
    assert err.value.field == "prism[0].half" and str(bad) in str(err.value)
    bad.write_text("h_max = ")
    with pytest.raises(ScenarioFileError, match="not valid TOML"):
        load_room(bad)
    bad.write_text('h_max = "high"\n')
    with pytest.raises(ScenarioFileError, match="h_max"):
        load_room(bad)
    with pytest.raises(ScenarioFileError, match="file not found"):
        load_room(tmp_path / "missing.toml")


def test_scenario_file_errors(tmp_path):
    (tmp_path / "room.toml").write_text("h_max = 3.0\n")
    path = tmp_path / "s.toml"
    path.write_text('room = "room.toml"\n[leg]\nstart = [0, 0, 1]\nend = [1, 0]\ntf_sched = 2\n'
                    "[limits]\nv_max = 2\na_max = 1\n")
    with pytest.raises(ScenarioFileError) as err:
        load_scenario(path)
    assert err.value.field == "leg.end"
    path.write_text('room = "room.toml"\n[leg]\nstart = [0, 0, 1]\nend = [1, 0, 1]\ntf_sched = 2\n'
                    "[limits]\nv_max = -2\na_max = 1\n")
    with pytest.raises(ScenarioFileError, match="limits.v_max"):
        load_scenario(path)
    path.write_text('room = "elsewhere.toml"\n')
    with pytest.raises(ScenarioFileError, match="does not exist") as err:
        load_scenario(path)
    assert err.value.field == "room" and str(path) in str(err.value)


@pytest.mark.parametrize("edit, field", [
    ("v_max = 1e12", "limits.v_max"),
    ('name = 3.0', "name"),
    ('description = ["a"]', "description"),
])
def test_implausible_numbers_and_non_string_names_are_refused(tmp_path, edit, field):
    (tmp_path / "room.toml").write_text("h_max = 3.0\n")
    path = tmp_path / "s.toml"
    key = edit.split(" = ")[0]
    top = edit if key in ("name", "description") else ""
    limits = edit if key == "v_max" else "v_max = 2"
    path.write_text(f'{top}\nroom = "room.toml"\n[leg]\nstart = [0, 0, 1]\nend = [1, 0, 1]\n'
                    f"tf_sched = 2\n[limits]\n{limits}\na_max = 1\n")
    with pytest.raises(ScenarioFileError) as err:
        load_scenario(path)
    assert err.value.field == field


def test_fuzz_findings_get_typed_errors(tmp_path):
    (tmp_path / "room.toml").write_text("h_max = 3.0\n")
    path = tmp_path / "s.toml"
    head = ('room = "room.toml"\n[leg]\nstart = [0, 0, 1]\nend = [6, 0, 1]\ntf_sched = 4\n'
            "[limits]\nv_max = 2\na_max = 1\n[[obstacle]]\nposition = [3, 2, 1]\n")
    path.write_text(head + "change = true\n")
    with pytest.raises(ScenarioFileError) as err:
        load_scenario(path)
    assert err.value.field == "obstacle[0].change"
    path.write_text(head + "d_safety = 0.0\n")
    scenario = load_scenario(path)
    with pytest.raises(InvalidProblemError, match="obstacles.d_safety"):
        check_problem(scenario.problem(dtype="float32"), scenario.config(25))


def test_vertical_leg_has_finite_cost_and_gradient():
    import jax

    room = make_room(np.zeros((0, 3)), np.zeros((0, 3)), h_max=5.0)
    leg = make_leg([1.0, 1.0, 0.5], [1.0, 1.0, 3.0], 3.0)
    p = make_problem(room, leg, v_max=2.0, a_max=1.0, b=1.0)
    c = Config(nstep=10)
    x = nlp.initial_guess(p, c).at[0].add(0.3)
    value, grad = jax.value_and_grad(nlp.objective)(x, p, c)
    assert np.isfinite(float(value)) and np.all(np.isfinite(np.asarray(grad)))
    assert float(value) > 0


_SCENARIO = ('room = "room.toml"\n[leg]\nstart = [0, 0, 1]\nend = [1, 0, 1]\ntf_sched = 2\n'
             "[limits]\nv_max = 2\na_max = 1\n")


@pytest.mark.parametrize("text, field, hint", [
    (_SCENARIO.replace("v_max", "vmax"), "limits.vmax", "did you mean 'v_max'?"),
    ("bogus_key = 3\n" + _SCENARIO, "bogus_key", "known keys here"),
    (_SCENARIO + "bogus_key = 3\n", "limits.bogus_key", "known keys here: v_max, a_max"),
    (_SCENARIO.replace("tf_sched = 2", "tf_sched = 2\nv_strat = [0, 0, 0]"), "leg.v_strat",
     "did you mean 'v_start'?"),
    (_SCENARIO + '[[obstacle]]\nname = "p"\nposition = [5, 0, 1]\nradious = 0.3\n',
     "obstacle[0].radious", "did you mean 'radius'?"),
    (_SCENARIO + "[wieghts]\na = 1\n", "wieghts", "did you mean 'weights'?"),
])
def test_unknown_scenario_key_gets_a_did_you_mean_error(tmp_path, text, field, hint):
    (tmp_path / "room.toml").write_text("h_max = 3.0\n")
    path = tmp_path / "s.toml"
    path.write_text(text)
    with pytest.raises(ScenarioFileError) as err:
        load_scenario(path)
    assert err.value.field == field
    assert hint in str(err.value) and "[extra]" in str(err.value)


def test_unknown_room_key_and_the_extra_table(tmp_path):
    room = tmp_path / "room.toml"
    room.write_text('h_max = 3.0\nclearence = 0.3\n')
    with pytest.raises(ScenarioFileError, match="did you mean 'clearance'"):
        load_room(room)
    room.write_text('h_max = 3.0\n[[prism]]\ncentre = [0, 0, 1]\nhalf = [1, 1, 1]\n')
    with pytest.raises(ScenarioFileError, match=r"prism\[0\].centre.*did you mean 'center'"):
        load_room(room)
    room.write_text('h_max = 3.0\n[extra]\nsurveyed_by = "me"\n')
    assert load_room(room).h_max == 3.0
    path = tmp_path / "s.toml"
    path.write_text(_SCENARIO + '[extra]\noperator = "me"\nflights = [1, 2]\n')
    assert load_scenario(path).v_max == 2.0
