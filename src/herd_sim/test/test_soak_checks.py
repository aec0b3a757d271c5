"""The soak's checks without a stack (herd_sim.soak): expected stamps from the simulator's own
counts, the bag comparison, RSS and wall-time statistics, option errors, burners. The soak
itself runs the stack in tests/test_soak.py."""

from __future__ import annotations

import os
import time

import pytest

from herd_sim import soak

DT = 50_000_000  # ns per step


def _episodes():
    # two lockstep episodes of 12 and 10 steps (frame_skip 5): 3 + 2 decisions
    return [{"episode": "0", "steps": "12", "frame_skip": "5", "dt": "0.05", "status": "timeout",
             "decisions": "3", "states_sent": "4", "answers_received": "3", "missed_decisions": "0"},
            {"episode": "1", "steps": "10", "frame_skip": "5", "dt": "0.05", "status": "timeout",
             "decisions": "2", "states_sent": "3", "answers_received": "3", "missed_decisions": "0"}]


def test_the_states_of_each_episode_follow_from_its_steps():
    a, b = soak.episode_stamps(_episodes())
    assert (a["asked"], a["final"], a["decisions"]) == ([0, 5 * DT, 10 * DT], 12 * DT, 3)
    # the next episode's first state is one step after the previous one's final state
    assert (b["asked"], b["final"], b["decisions"]) == ([13 * DT, 18 * DT], 23 * DT, 2)
    assert b["states"] == [13 * DT, 18 * DT, 23 * DT]


def _contents(episodes=None, drop=None, forces_extra=0):
    exp = soak.episode_stamps(episodes or _episodes())
    states = [s for e in exp for s in e["states"]]
    c = soak.BagContents()
    for topic in soak.STATE_TOPICS:
        got = [s for s in states if not (drop and drop[0] == topic and s == drop[1])]
        c.stamps[topic] = {s: 1 for s in got}
        c.counts[topic] = len(got)
    # answers: every state that asked for one, the final states too (the simulator took all but
    # the last one's, which came after it was done)
    answers = states + [states[-1] + k for k in range(1, forces_extra + 1)]
    c.stamps[soak.FORCE_TOPIC] = {s: 1 for s in answers}
    c.counts[soak.FORCE_TOPIC] = len(answers)
    n = len(exp)
    c.counts[soak.EPISODE_TOPIC] = 2 * n + 1
    for topic in soak.PER_EPISODE_TOPICS:
        c.counts[topic] = n
    return c


def test_a_complete_bag_passes_and_each_loss_is_named():
    rows, failures = soak.check_bag(_contents(), _episodes(), "lockstep")
    assert failures == [] and all(r["ok"] for r in rows)
    force = next(r for r in rows if r["topic"] == soak.FORCE_TOPIC)
    assert force["bag"] == 7 and "1 more than the simulator took" in force["note"]
    _, failures = soak.check_bag(_contents(drop=("/herd/shepherd/odom", 18 * DT)), _episodes(), "lockstep")
    assert len(failures) == 1 and failures[0].startswith("/herd/shepherd/odom: 1 states missing")
    assert "0.900 s" in failures[0] and "6 messages, the simulator sent 7" in failures[0]


def test_answers_missing_or_more_than_one_extra_fail_in_lockstep_only():
    c = _contents()
    del c.stamps[soak.FORCE_TOPIC][5 * DT]
    c.counts[soak.FORCE_TOPIC] -= 1
    _, failures = soak.check_bag(c, _episodes(), "lockstep")
    assert len(failures) == 1 and "1 answers missing (first to the state at 0.250 s)" in failures[0]
    _, failures = soak.check_bag(_contents(forces_extra=1), _episodes(), "lockstep")
    assert len(failures) == 1 and "2 more than the simulator took" in failures[0]
    assert soak.check_bag(_contents(forces_extra=1), _episodes(), "realtime")[1] == []
    c = _contents()
    c.counts[soak.FORCE_TOPIC] = 5  # fewer than the simulator received: lost in any mode
    assert "answers the simulator took are not in the bag" in soak.check_bag(c, _episodes(), "realtime")[1][0]


def test_episode_messages_are_counted_exactly():
    c = _contents()
    c.counts["/herd/controller/status"] = 3
    c.counts[soak.EPISODE_TOPIC] = 4
    _, failures = soak.check_bag(c, _episodes(), "lockstep")
    assert failures == ["/herd/episode: 4 messages, expected 5",
                        "/herd/controller/status: 3 messages, expected 2 (one per episode)"]


def test_in_realtime_the_controller_status_is_expected_for_the_episodes_it_answered_in():
    c = _contents()
    for s in (13 * DT, 18 * DT, 23 * DT):  # no answer in the second episode (still waiting for its field)
        del c.stamps[soak.FORCE_TOPIC][s]
    c.counts[soak.FORCE_TOPIC] = 4
    c.counts["/herd/controller/status"] = 1
    eps = _episodes()
    eps[1]["answers_received"] = "0"
    eps[0]["answers_received"] = "4"
    rows, failures = soak.check_bag(c, eps, "realtime")
    assert failures == []
    status = next(r for r in rows if r["topic"] == "/herd/controller/status")
    assert (status["bag"], status["expected"]) == (1, 1)
    assert soak.check_bag(c, eps, "lockstep")[1][-1] == ("/herd/controller/status: 1 messages, expected 2 "
                                                          "(one per episode)")


def test_a_simulator_count_that_contradicts_its_steps_is_a_failure():
    eps = _episodes()
    eps[1]["decisions"] = "3"
    _, failures = soak.check_bag(_contents(), eps, "lockstep")
    assert failures == ["episode 2: the simulator counts 3 decisions, its 10 steps imply 2"]


def test_the_stamp_is_read_from_the_cdr_header():
    rclpy_ser = pytest.importorskip("rclpy.serialization")
    from builtin_interfaces.msg import Time
    from geometry_msgs.msg import PoseStamped
    from rosgraph_msgs.msg import Clock

    msg = PoseStamped()
    msg.header.stamp = Time(sec=12, nanosec=345)
    msg.header.frame_id = "world"
    assert soak.stamp_of(rclpy_ser.serialize_message(msg)) == 12_000_000_345
    assert soak.stamp_of(rclpy_ser.serialize_message(Clock(clock=Time(sec=3, nanosec=7)))) == 3_000_000_007
    assert soak.stamp_of(b"\x00\x01") is None


def _samples(values, per_episode=1.0, shutdown=()):
    out = [soak.Sample(t=float(k), episodes=min(k // 2, 100), rss={"p": v * 2**20}, load=1.0)
           for k, v in enumerate(values)]
    last = out[-1].episodes
    out += [soak.Sample(t=float(len(out) + k), episodes=last, rss={"p": v * 2**20}, load=1.0)
            for k, v in enumerate(shutdown)]
    return out


def test_rss_growth_is_measured_after_the_warm_up_and_without_the_shutdown():
    flat = soak.rss_stats(_samples([10] + [100.0] * 40, shutdown=[20.0, 5.0]), warmup=2, bound_mb=5, episodes=20)
    p = flat["p"]
    assert p["growth_mb"] == 0.0 and p["within_bound"] and p["last_mb"] == 100.0 and p["max_mb"] == 100.0
    assert abs(p["slope_mb_per_100_episodes"]) < 1e-9
    grow = soak.rss_stats(_samples([100.0 + 0.5 * k for k in range(41)]), warmup=2, bound_mb=5, episodes=20)["p"]
    assert grow["growth_mb"] > 5 and not grow["within_bound"]
    assert grow["slope_mb_per_100_episodes"] == pytest.approx(100.0, rel=0.05)  # 1 MB per episode


def test_wall_time_per_episode_and_its_stability():
    statuses = []
    for ep in range(40):
        start = ep * 1_000_000_000
        wall = 0.5e9 if ep < 20 else 1.2e9
        statuses += [(start, {"episode": str(ep), "status": "running"}),
                     (int(start + wall), {"episode": str(ep), "status": "timeout", "decisions": "10"})]
    statuses.append((41_000_000_000, {"status": "finished"}))
    w = soak.wall_stats(statuses, warmup=2, ratio_bound=2.0)
    assert w["episodes"] == 40 and w["first_tenth_median_s"] == pytest.approx(0.5)
    assert w["last_tenth_median_s"] == pytest.approx(1.2) and w["stable"] is False
    assert soak.wall_stats(statuses, warmup=2, ratio_bound=3.0)["stable"] is True
    assert w["decisions_per_s_median"] == pytest.approx((20 + 8.333333) / 2, rel=1e-3)
    assert soak.percentile([1, 2, 3, 4], 0.5) == 2.5


@pytest.mark.parametrize("argv,message", [
    (["--episodes", "0"], "--episodes must be >= 1"),
    (["--max-steps", "0"], "--max-steps must be >= 1"),
    (["--realtime-factor", "2"], "--realtime-factor needs --mode realtime"),
    (["--mode", "realtime", "--realtime-factor", "0"], "--realtime-factor must be in [0.01, 100]"),
    (["--mode", "realtime", "--realtime-factor", "nan"], "--realtime-factor must be in [0.01, 100]"),
    (["--burners", "-1"], "--burners must be in [0, 64]"),
    (["--rss-period", "0"], "--rss-period must be in (0, 60]"),
    (["--wall-ratio-bound", "0.5"], "--wall-ratio-bound must be a finite number >= 1"),
    (["--episodes", "10", "--warmup", "10"], "--warmup must be in [0, episodes - 1]"),
    (["--scenario", "moon"], "--scenario 'moon' is not one of"),
    (["--controller", "nobody"], "--controller 'nobody' is not installed"),
    (["--param", "x"], "--param takes NAME:=VALUE"),
    (["--domain-id", "233"], "--domain-id must be in [0, 232]"),
])
def test_bad_options_exit_2_saying_why(argv, message, capsys, tmp_path):
    with pytest.raises(SystemExit) as err:
        soak.parse(argv + ["--out", str(tmp_path / "o")])
    assert err.value.code == 2
    assert message in capsys.readouterr().err


def test_an_out_path_that_is_a_file_is_refused(capsys, tmp_path):
    f = tmp_path / "file"
    f.write_text("x")
    with pytest.raises(SystemExit):
        soak.parse(["--out", str(f)])
    assert "exists and is not a directory" in capsys.readouterr().err


def test_defaults_fill_in_warmup_timeout_and_the_realtime_factor(tmp_path):
    a = soak.parse(["--out", str(tmp_path), "--episodes", "200", "--mode", "realtime"])
    assert (a.warmup, a.timeout, a.realtime_factor) == (20, 2120.0, 1.0)
    assert soak.default_warmup(3) == 2 and soak.default_warmup(1000) == 50


def test_burners_burn_until_killed_by_pid():
    burners = soak.start_burners(2)
    try:
        time.sleep(0.3)
        assert all(b.poll() is None for b in burners)
        started = [(b.pid, soak.start_time(b.pid)) for b in burners]
        assert all(soak.running(pid, st) for pid, st in started)
        assert all(soak.rss_bytes(b.pid) > 0 for b in burners)
    finally:
        soak.stop_burners(burners)
    assert all(b.returncode is not None for b in burners)
    assert not any(soak.running(pid, st) for pid, st in started)
    assert soak.rss_bytes(os.getpid()) > 0


def test_a_run_cut_short_is_checked_on_its_finished_episodes_only():
    eps = _episodes()
    c = _contents()
    # the third episode had begun: its first states, answers, start status, map, goal, ...
    for topic in soak.STATE_TOPICS:
        c.stamps[topic].update({24 * DT: 1, 29 * DT: 1})
        c.counts[topic] += 2
    c.stamps[soak.FORCE_TOPIC][24 * DT] = 1
    c.counts[soak.FORCE_TOPIC] += 1
    c.counts[soak.EPISODE_TOPIC] -= 1  # a start status, no 'finished'
    for topic in soak.PER_EPISODE_TOPICS:
        c.counts[topic] += 1
    assert len(soak.check_bag(c, eps, "lockstep")[1]) > 5
    rows, failures = soak.check_bag(c, eps, "lockstep", partial=True)
    assert failures == [], failures
    # a state of a finished episode missing is still a loss
    del c.stamps["/herd/sheep"][18 * DT]
    c.counts["/herd/sheep"] -= 1
    assert soak.check_bag(c, eps, "lockstep", partial=True)[1][0].startswith("/herd/sheep: 1 states missing")
