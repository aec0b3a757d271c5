"""Fuzzed simulator core: whatever force a controller sends and whatever sheep count or
coefficients a configuration declares valid, the simulation stays physical; whatever a
configuration file says, a bad value is refused where it enters, naming the key, the value
and the allowed range.

Properties (hypothesis; example counts from the root conftest's profiles, ``HERD_FUZZ=long``
for the long search):

1. Any float force (NaN, +-inf, huge, subnormal) for any decision, any scenario, any sheep
   count in ``SimConfig``'s declared range 1..500: positions and velocities stay finite, every
   agent ends every decision inside the world and outside every obstacle, sheep never exceed
   ``max_speed``, and exactly the non-finite forces are counted as rejected.
2. The same with coefficients drawn anywhere in their declared ranges (time step, speeds,
   masses, dampings, force limits, view radius, clearance).
3. The simulator node's force path (``EpisodeSequence.apply`` after ``Lockstep.answer``, the
   pure core of ``sim_node``): non-finite forces are rejected and counted, never held as the
   command for a missed decision, and never reach the state.
4. ``clip_force``: a finite force keeps its direction and is capped at ``max_force``.
5. ``load_config``: any YAML document gives a SimConfig or a ValueError naming the file; a bad
   value of any field gives a ValueError naming the file, the key, the value and the range.
"""

from __future__ import annotations

import dataclasses
import functools
import math

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from herd_sim.dynamics import clip_force
from herd_sim.episode import HerdSim, make_episode
from herd_sim.lockstep import Lockstep, LockstepTimeouts, PublishState
from herd_sim.params import SimConfig, load_config
from herd_sim.scenarios import SCENARIOS
from herd_sim.sequence import EpisodeSequence

EXAMPLES = settings().max_examples  # the loaded profile's count; costly tests take a fraction

ANY_FLOAT = st.floats(allow_nan=True, allow_infinity=True)
FORCES = st.lists(st.tuples(ANY_FLOAT, ANY_FLOAT), min_size=1, max_size=4)
# Every count in the declared range may be drawn; small flocks are cheaper and where most edge
# cases are (one sheep: no neighbours), so they are drawn more often; 500 is an explicit example.
N_SHEEP = st.one_of(st.integers(1, 12), st.integers(1, 500))
SEEDS = st.integers(0, 3)  # the scene generators are fuzzed over all seeds in test_fuzz_scenes


@functools.lru_cache(maxsize=64)
def _episode(kind: str, seed: int, n_sheep: int):
    return make_episode(kind, seed, SimConfig(n_sheep=n_sheep))


def _check_physical(sim: HerdSim, cfg: SimConfig, where: str) -> None:
    s = sim.state
    for name in ("sheep_pos", "sheep_vel", "shepherd_pos", "shepherd_vel"):
        assert np.all(np.isfinite(getattr(s, name))), f"{where}: non-finite {name}"
    for i, ep in enumerate(sim.episodes):
        world = ep.scene.world
        agents = np.concatenate([s.sheep_pos[i], s.shepherd_pos[i][None]])
        clearance = world.signed_distance(agents)  # < 0 inside an obstacle or outside the world
        assert np.all(clearance > 0.0), (
            f"{where}: agent(s) {np.flatnonzero(clearance <= 0).tolist()} not in free space at "
            f"{agents[clearance <= 0].tolist()} (signed distance {clearance[clearance <= 0].tolist()})")
        speed = np.linalg.norm(s.sheep_vel[i], axis=-1)
        assert np.all(speed <= cfg.sheep.max_speed * (1 + 1e-9)), f"{where}: sheep faster than max_speed"


def _run(kind, seed, cfg, forces, episode=None):
    ep = episode or make_episode(kind, seed, cfg)
    sim = HerdSim([ep], cfg)
    _check_physical(sim, cfg, "initial state")
    expected_rejections = 0
    for k, (fx, fy) in enumerate(forces):
        if not sim.done[0] and not (math.isfinite(fx) and math.isfinite(fy)):
            expected_rejections += 1
        sim.step(np.array([[fx, fy]]))
        _check_physical(sim, cfg, f"{kind} seed {seed} after decision {k} (force {fx!r}, {fy!r})")
    assert int(sim.rejected[0]) == expected_rejections
    return sim


@settings(max_examples=max(5, EXAMPLES * 2 // 3))
@given(kind=st.sampled_from(SCENARIOS), seed=SEEDS, n_sheep=N_SHEEP, forces=FORCES)
@example(kind="fences-3", seed=0, n_sheep=500, forces=[(1e308, -1e308), (math.nan, 0.0)])
@example(kind="filter-0", seed=1, n_sheep=1, forces=[(math.inf, -math.inf), (5e-324, -0.0), (15.0, 15.0)])
def test_any_force_keeps_the_state_finite_and_every_agent_in_free_space(kind, seed, n_sheep, forces):
    """Property 1: forces of any float value never break the state or the free-space invariant,
    and the count of rejected forces is exactly the number of non-finite ones sent while running."""
    cfg = SimConfig(n_sheep=n_sheep)
    _run(kind, seed, cfg, forces, _episode(kind, seed, n_sheep))


# Coefficients anywhere in their declared ranges (params.py); upper bounds of the open-ended
# ones are large but physical enough for a few decisions to run in milliseconds.
COEFFICIENTS = st.fixed_dictionaries({
    "world": st.fixed_dictionaries({
        "dt": st.floats(1e-4, 1.0), "clearance": st.floats(0.75, 5.0)}),
    "sheep": st.fixed_dictionaries({
        "mass": st.floats(1e-3, 1e3), "damping": st.floats(0.0, 1e3), "max_force": st.floats(1e-3, 1e3),
        "max_speed": st.floats(1e-3, 1e3), "view_radius": st.floats(0.5, 39.0),
        "fear": st.floats(0.0, 1000.0), "obstacle": st.floats(0.0, 1000.0),
        "restitution": st.floats(0.0, 1.0)}),
    "shepherd": st.fixed_dictionaries({
        "mass": st.floats(1e-3, 1e3), "damping": st.floats(1e-3, 1e3), "max_force": st.floats(1e-3, 100.0),
        "restitution": st.floats(0.0, 1.0)}),
})


@settings(max_examples=max(5, EXAMPLES // 2))
@given(kind=st.sampled_from(SCENARIOS), seed=SEEDS, n_sheep=st.integers(1, 12), coefficients=COEFFICIENTS,
       forces=st.lists(st.tuples(st.floats(-1e3, 1e3), st.floats(-1e3, 1e3)), min_size=1, max_size=4))
def test_any_valid_coefficients_keep_the_state_finite_and_every_agent_in_free_space(
        kind, seed, n_sheep, coefficients, forces):
    """Property 2: every configuration the params dataclasses accept simulates physically."""
    cfg = SimConfig(n_sheep=n_sheep).replace(**coefficients)
    _run(kind, seed, cfg, forces)


@settings(max_examples=max(5, EXAMPLES // 2))
@given(n_sheep=st.integers(1, 8), answers=st.lists(st.tuples(ANY_FLOAT, ANY_FLOAT), min_size=1, max_size=6))
@example(n_sheep=3, answers=[(1.0, 2.0), (math.nan, 1.0), (0.0, -math.inf)])
def test_the_nodes_force_path_rejects_and_counts_non_finite_forces(n_sheep, answers):
    """Property 3: through the lockstep machine and the episode sequence (what ``sim_node`` calls),
    each non-finite answer is counted once, the held command stays the last finite answer, and
    the state stays finite."""
    cfg = SimConfig(n_sheep=n_sheep)
    seq = EpisodeSequence("open", 0, 1, cfg)
    assert seq.start_next()
    now = [0.0]
    timeouts = LockstepTimeouts()
    machine = Lockstep(timeouts, clock=lambda: now[0])
    machine.begin_episode()
    machine.observe_controller(True)
    now[0] += timeouts.settle_s
    assert isinstance(machine.tick(), PublishState)
    last_finite = (0.0, 0.0)
    sent = 0
    for k, force in enumerate(answers):
        if seq.done:
            break
        stamp = 1000 + k
        machine.state_published(stamp)  # the node publishes the state, then the answer arrives
        advance = machine.answer(stamp, force)
        assert advance is not None and not advance.missed
        if all(math.isfinite(v) for v in force):
            last_finite = tuple(float(v) for v in force)
        else:
            sent += 1
        assert machine.command == last_finite
        seq.apply(advance.force)
        assert np.all(np.isfinite(seq.sim.state.shepherd_pos)) and np.all(np.isfinite(seq.sim.state.sheep_pos))
    assert seq.sim.result(0).rejected_forces == sent


FINITE = st.floats(allow_nan=False, allow_infinity=False)


@given(fx=st.floats(-1e150, 1e150), fy=st.floats(-1e150, 1e150), max_force=st.floats(1e-3, 100.0))
def test_clip_force_keeps_direction_and_caps_magnitude(fx, fy, max_force):
    """Property 4 (ordinary magnitudes): the applied force is the command scaled by
    ``min(1, max_force / |f|)``: same direction, magnitude ``min(|f|, max_force)``."""
    out = clip_force(np.array([[fx, fy]]), max_force)[0]
    mag = math.hypot(fx, fy)
    assert math.hypot(*out) == pytest.approx(min(mag, max_force), rel=1e-9, abs=1e-300)
    if mag > 0:  # the same unit direction
        np.testing.assert_allclose(out / math.hypot(*out), np.array([fx, fy]) / mag, rtol=0, atol=1e-9)


@settings(max_examples=max(5, EXAMPLES // 3))
@given(fx=FINITE, fy=FINITE)
@example(fx=1e155, fy=0.0)
def test_clip_force_caps_huge_finite_forces_instead_of_zeroing_them(fx, fy):
    """Property 4 (all finite magnitudes): a finite command above ``max_force`` is applied at
    ``max_force``, whatever its size (regression: beyond ~1e154, f * f overflowed and the force
    was applied as zero)."""
    out = clip_force(np.array([[fx, fy]]), 15.0)[0]
    assert math.hypot(*out) == pytest.approx(min(math.hypot(fx, fy), 15.0), rel=1e-9, abs=1e-300)


# -- configuration files ----------------------------------------------------------------------

# The declared ranges (params.py): (low, high, low_open); None = unbounded on that side.
FLOAT_RANGES = {
    ("world", "size"): (10.0, 10000.0, False), ("world", "px_per_m"): (0.0, None, True),
    ("world", "dt"): (0.0, 1.0, True), ("world", "clearance"): (0.75, 5.0, False),
    ("sheep", "mass"): (0.0, None, True), ("sheep", "damping"): (0.0, None, False),
    ("sheep", "max_force"): (0.0, None, True), ("sheep", "max_speed"): (0.0, None, True),
    ("sheep", "view_radius"): (0.0, None, True),
    **{("sheep", k): (0.0, 1000.0, False) for k in ("separation", "alignment", "cohesion", "fear", "obstacle")},
    ("sheep", "restitution"): (0.0, 1.0, False),
    ("shepherd", "mass"): (0.0, None, True), ("shepherd", "damping"): (0.0, None, True),
    ("shepherd", "max_force"): (0.0, 100.0, True), ("shepherd", "restitution"): (0.0, 1.0, False),
    **{("episode", k): (0.0, None, True) for k in ("flock_radius_penalty", "flock_radius_limit",
                                                     "shepherd_distance_penalty", "shepherd_distance_limit")},
}
INT_RANGES = {("episode", "max_steps"): (1, None), ("episode", "frame_skip"): (1, 100),
              ("episode", "violation_patience"): (0, None), (None, "n_sheep"): (1, 500)}
BOOL_FIELDS = {("episode", "violations")}
FIELDS = sorted(FLOAT_RANGES) + sorted(INT_RANGES, key=str) + sorted(BOOL_FIELDS)

YAML_SCALARS = st.one_of(st.none(), st.booleans(), st.integers(-10**6, 10**6), ANY_FLOAT,
                         st.text(max_size=8))
YAML_VALUES = st.recursive(YAML_SCALARS, lambda inner: st.one_of(
    st.lists(inner, max_size=3), st.dictionaries(st.text(max_size=6), inner, max_size=3)), max_leaves=6)


def _accepted(key, value) -> bool:
    """Does the declared range admit ``value`` for ``key``? (the specification, not the code)"""
    if key in BOOL_FIELDS:
        return isinstance(value, bool)
    if key in INT_RANGES:
        low, high = INT_RANGES[key]
        return (isinstance(value, int) and not isinstance(value, bool) and value >= low
                and (high is None or value <= high))
    low, high, low_open = FLOAT_RANGES[key]
    if not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value):
        return False
    return (value > low if low_open else value >= low) and (high is None or value <= high)


def _write(tmp_path_factory, data) -> str:
    path = tmp_path_factory.mktemp("cfg") / "sim.yaml"
    path.write_text(yaml.safe_dump(data))
    return str(path)


def _range_words(key) -> list[str]:
    """What the error must show of the range: its bounds."""
    if key in BOOL_FIELDS:
        return ["true", "false"]
    if key in INT_RANGES:
        return [str(b) for b in INT_RANGES[key] if b is not None]
    low, high, _ = FLOAT_RANGES[key]
    return [str(b) for b in (low, high) if b is not None]


@settings(suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(key=st.sampled_from(FIELDS), value=YAML_VALUES)
@example(key=("world", "dt"), value=math.nan)
@example(key=("sheep", "mass"), value=math.inf)
@example(key=("episode", "max_steps"), value=True)
@example(key=("episode", "violations"), value="false")
@example(key=(None, "n_sheep"), value=0)
def test_a_bad_value_in_a_config_file_is_refused_naming_file_key_value_and_range(tmp_path_factory, key, value):
    """Property 5 (values): a field's value is accepted exactly when its declared range admits
    it; otherwise load_config raises ValueError naming the file, the key, the value and the range."""
    section, name = key
    data = {name: value} if section is None else {section: {name: value}}
    if section == "episode" and ("penalty" in name or "limit" in name) and _accepted(key, value):
        # a penalty must not exceed its limit: set the partner so that the pair is consistent
        partner = name.replace("penalty", "limit") if "penalty" in name else name.replace("limit", "penalty")
        data[section][partner] = value
    path = _write(tmp_path_factory, data)
    value = yaml.safe_load(yaml.safe_dump(value))  # as the file holds it (mapping keys sorted)
    if _accepted(key, value):
        cfg = load_config(path)
        got = getattr(cfg, name) if section is None else getattr(getattr(cfg, section), name)
        assert got == value
        return
    with pytest.raises(ValueError) as err:
        load_config(path)
    msg = str(err.value)
    assert path in msg
    assert (name if section is None else f"{section}.{name}") in msg
    shown = repr(value) if isinstance(value, str) else str(value)
    assert shown in msg or repr(value) in msg, f"value {value!r} not in {msg!r}"
    for word in _range_words(key):
        assert word in msg, f"range bound {word!r} not in {msg!r}"


@settings(suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(document=YAML_VALUES)
@example(document=[1, 2])
@example(document=5)
@example(document={"randomization": {"fear": {"low": 3.0, "high": 1.0}}})
@example(document={"randomization": {"fear": {"low": math.nan, "high": 1.0}}})
def test_any_yaml_document_gives_a_config_or_a_value_error_naming_the_file(tmp_path_factory, document):
    """Property 5 (documents): whatever the file holds, load_config returns a SimConfig or raises
    ValueError naming the file (never TypeError, KeyError, AttributeError...)."""
    path = _write(tmp_path_factory, document)
    try:
        cfg = load_config(path)
    except ValueError as err:
        assert path in str(err)
    else:
        assert isinstance(cfg, SimConfig)


@pytest.mark.parametrize("key", ["separation", "alignment", "cohesion", "fear"])
def test_a_bad_randomization_range_names_its_key(tmp_path_factory, key):
    """A randomization range's error says which range (``randomization.fear``), not just 'range'."""
    path = _write(tmp_path_factory, {"randomization": {key: {"low": 2.0, "high": 1.0}}})
    with pytest.raises(ValueError, match=f"randomization.{key}"):
        load_config(path)


def test_every_declared_field_is_in_the_fuzzed_specification():
    """The tables above cover every field of SimConfig's sections (a new field must be added)."""
    declared = {(None, "n_sheep")}
    for section in ("world", "sheep", "shepherd", "episode"):
        declared |= {(section, f.name) for f in dataclasses.fields(getattr(SimConfig(), section))}
    assert declared == set(FIELDS)
