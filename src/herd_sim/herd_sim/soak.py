"""``python -m herd_sim.soak`` (``ros2 run herd_sim soak``): many episodes through the ROS stack, checked.

The soak of issue 25 (docs/reliability.md, "Soak"). It runs the real stack with the bring-up
(``herd_sim.bringup``: recorder, planner, controller, simulator as separate processes, the
simulator's episodes back to back, every ``/herd`` topic and ``/clock`` recorded to one bag),
optionally with ``--burners K`` busy-loop processes beside it (CPU load; killed by pid at the
end), samples the resident memory (RSS: psutil when installed, else ``/proc/<pid>/status``
``VmRSS``) of the bring-up and of every process it started every ``--rss-period`` s, and then
checks the guarantees:

- **lockstep**: no missed decision in any episode (``missed_decisions`` of the simulator's end
  statuses, summed);
- **nothing lost**: the bag holds every state the simulator published (on each of ``sheep``,
  ``sheep/state``, ``shepherd``, ``shepherd/odom`` and ``/clock``: exactly the stamps the
  episodes' steps imply, as many messages as the simulator's ``states_sent``), every answer the
  simulator received (``shepherd/force``: at least ``answers_received``; in lockstep one answer
  to every state that asked for one, and at most one more: the answer to the last final state,
  which comes after the simulator is done) and every episode message (``episode`` 2 N + 1,
  ``map``, ``goal``, ``markers`` and ``controller/status`` N each); ``bag_report`` splits the bag
  into the N episodes and each agrees with the simulator's summary (success, steps, paths);
- **memory flat**: every process's RSS grows by at most ``--rss-bound-mb`` from just after the
  warm-up (the first ``--warmup`` episodes) to the end of the run (medians of the first and last
  tenth of the samples after the warm-up); the slope per 100 episodes is reported;
- **wall time stable**: the median wall time of an episode in the last tenth of the run is at
  most ``--wall-ratio-bound`` times the median of the first tenth after the warm-up (the bag's
  own times: the recorder's reception of each episode's start and end status); median, p95 and
  the trend per 100 episodes are reported;
- **nothing left**: after the run no process the soak or the bring-up started is running.

In ``--mode realtime`` (``--realtime-factor F``) missed decisions do not apply; the simulator's
deadline misses (decision slots its timer passed over, ``deadline_misses`` and
``max_lateness_ms`` per episode) are counted and reported, and nothing may be lost all the same.

Writes ``soak.json`` and ``soak.md`` (and the bring-up's logs, ``summary.json`` and the bag) into
``--out``. Exit status: 0 every guarantee holds; 1 a guarantee failed (each failure printed with
its reason); 2 a bad option; 3 the run itself failed (the bring-up's exit status was not 0, it
ran past ``--timeout``, no bag or summary) - the report is written as far as it goes; 130
interrupted.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import shlex
import signal
import statistics
import struct
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

from herd_sim import topics as T

try:  # not a dependency: /proc serves where it is missing
    import psutil
except ImportError:  # pragma: no cover - depends on the venv
    psutil = None


STATE_TOPICS = tuple(map(T.absolute, (T.SHEEP, T.SHEEP_STATE, T.SHEPHERD, T.SHEPHERD_ODOM, T.CLOCK)))
"""Topics with one message per state publication (the stamp of the state)."""
FORCE_TOPIC = T.absolute(T.FORCE)
SUBGOAL_TOPIC = T.absolute(T.SUBGOAL)
EPISODE_TOPIC = T.absolute(T.EPISODE)
PER_EPISODE_TOPICS = tuple(map(T.absolute, (T.MAP, T.GOAL, T.MARKERS, T.CONTROLLER_STATUS)))
"""Topics with exactly one message per episode."""
STATUS_TOPIC = T.absolute(T.CONTROLLER_STATUS)
STAMPED = set(STATE_TOPICS) | {FORCE_TOPIC, SUBGOAL_TOPIC}

DEFAULT_RSS_BOUND_MB = 25.0
DEFAULT_WALL_RATIO_BOUND = 2.0

EXIT_OK, EXIT_GUARANTEE, EXIT_USAGE, EXIT_RUN, EXIT_INTERRUPTED = 0, 1, 2, 3, 130

_ROW = re.compile(r"^\s*(\d+)\s+(-?\d+)\s+(\S+)\s+(\d+)\s")
"""A bring-up episode row: episode (1-based), seed, status, steps, ..."""


# ---------------------------------------------------------------------------------------------
# processes: RSS, liveness, burners


def rss_bytes(pid: int) -> int | None:
    """Resident set size of ``pid`` in bytes; None when the process is gone (psutil when
    installed, else ``VmRSS`` of ``/proc/<pid>/status``)."""
    if psutil is not None:
        try:
            return int(psutil.Process(pid).memory_info().rss)
        except (psutil.NoSuchProcess, psutil.AccessDenied, psutil.ZombieProcess):
            return None
    try:
        text = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return None
    for line in text.splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) * 1024  # kB
    return None  # a zombie has no VmRSS


def start_time(pid: int) -> str | None:
    """The process's start time (clock ticks since boot): tells a pid from a reused one."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[19]
    except (OSError, IndexError):
        return None


def running(pid: int, started: str | None) -> bool:
    """``pid`` is the process that started at ``started`` and is not a zombie."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return False
    return state != "Z" and start_time(pid) == started


BURNER_CODE = "while True:\n    pass\n"


def start_burners(k: int) -> list[subprocess.Popen]:
    """``k`` busy-loop Python processes, each in its own session (stopped by :func:`stop_burners`)."""
    return [subprocess.Popen([sys.executable, "-c", BURNER_CODE], stdin=subprocess.DEVNULL,
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
            for _ in range(k)]


def stop_burners(burners: list[subprocess.Popen]) -> None:
    """SIGKILL each burner by its pid (never by name) and reap it."""
    for b in burners:
        if b.poll() is None:
            try:
                os.kill(b.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
    for b in burners:
        try:
            b.wait(timeout=10)
        except subprocess.TimeoutExpired:
            pass


# ---------------------------------------------------------------------------------------------
# analysis (pure)


def _median(values) -> float:
    values = list(values)
    return float(statistics.median(values)) if values else float("nan")


def percentile(values, q: float) -> float:
    """The ``q``-quantile (0..1) by linear interpolation; NaN for no values."""
    xs = sorted(float(v) for v in values)
    if not xs:
        return float("nan")
    pos = (len(xs) - 1) * q
    lo, hi = math.floor(pos), math.ceil(pos)
    return xs[lo] + (xs[hi] - xs[lo]) * (pos - lo)


def slope(xs, ys) -> float:
    """Least-squares slope of ys over xs; 0 when xs do not vary (or fewer than two points)."""
    xs, ys = [float(x) for x in xs], [float(y) for y in ys]
    if len(xs) < 2:
        return 0.0
    mx, my = sum(xs) / len(xs), sum(ys) / len(ys)
    sxx = sum((x - mx) ** 2 for x in xs)
    if sxx == 0:
        return 0.0
    return sum((x - mx) * (y - my) for x, y in zip(xs, ys)) / sxx


def default_warmup(episodes: int) -> int:
    """Episodes before the memory and wall-time baselines: a tenth of the run, 5 to 50."""
    return min(max(5, episodes // 10), 50, max(episodes - 1, 0))


@dataclass
class Sample:
    t: float  # s since the start of the run
    episodes: int  # episodes finished by then
    rss: dict  # process name -> bytes
    load: float  # 1-minute load average


def rss_stats(samples: list[Sample], warmup: int, bound_mb: float, episodes: int | None = None) -> dict:
    """Per process, over the samples taken while the episodes ran (from the end of the first
    episode, the stack up, to the first sample after the last one, so the shutdown is left out):
    first / max / last RSS (MB), the baseline and end medians after the warm-up (the first and
    the last tenth of the samples taken from episode ``warmup`` on), the growth between them,
    the slope (MB per 100 episodes) and whether the growth is within ``bound_mb``."""
    if episodes is not None:
        done = [k for k, s in enumerate(samples) if s.episodes >= episodes]
        samples = samples[:done[0] + 1] if done else samples
    running = [s for s in samples if s.episodes >= 1]
    samples = running or samples
    names = []
    for s in samples:
        names += [n for n in s.rss if n not in names]
    out = {}
    for name in names:
        seq = [(s.episodes, s.rss[name] / 2**20) for s in samples if name in s.rss]
        after = [(e, v) for e, v in seq if e >= warmup] or seq
        k = max(1, len(after) // 10)
        base, end = _median(v for _, v in after[:k]), _median(v for _, v in after[-k:])
        growth = end - base
        out[name] = {"samples": len(seq), "first_mb": seq[0][1], "max_mb": max(v for _, v in seq),
                     "last_mb": seq[-1][1], "baseline_mb": base, "end_mb": end, "growth_mb": growth,
                     # (over fewer than 10 episodes a slope per 100 says nothing)
                     "slope_mb_per_100_episodes": (100.0 * slope([e for e, _ in after], [v for _, v in after])
                                                   if after[-1][0] - after[0][0] >= 10 else None),
                     "within_bound": growth <= bound_mb}
    return out


def episode_stamps(episodes: list[dict]) -> list[dict]:
    """The state stamps (ns) each episode of a run must have published, from the simulator's end
    statuses in episode order: the global step starts at 0 and the next episode's first state
    is one step after the previous one's last (``herd_sim.sequence``); a state every
    ``frame_skip`` steps that asked for a decision, plus the final state at ``steps``."""
    out = []
    offset = 0
    for v in episodes:
        steps, fs, dt = int(v["steps"]), int(v.get("frame_skip", 5)), float(v.get("dt", 0.05))

        def ns(step: int) -> int:
            return int(round(step * dt * 1e9))

        asked = [ns(offset + j) for j in range(0, steps, fs)] or [ns(offset)]
        final = ns(offset + steps)
        out.append({"episode": int(v["episode"]), "asked": asked, "final": final,
                    "states": sorted(set(asked) | {final}), "decisions": len(range(0, steps, fs))})
        offset += steps + 1
    return out


def stamp_of(data: bytes) -> int | None:
    """The header stamp (ns) of a CDR message whose first field is a ``std_msgs/Header`` or a
    ``builtin_interfaces/Time`` (``rosgraph_msgs/Clock``): ``sec`` and ``nanosec`` right after
    the 4-byte encapsulation header."""
    if len(data) < 12:
        return None
    endian = "<" if data[1] & 1 else ">"
    sec, nanosec = struct.unpack_from(endian + "iI", data, 4)
    return sec * 1_000_000_000 + nanosec


@dataclass
class BagContents:
    counts: dict = field(default_factory=dict)  # topic -> messages
    stamps: dict = field(default_factory=dict)  # stamped topic -> {stamp ns: messages}
    statuses: list = field(default_factory=list)  # (log ns, values) of the episode topic


def read_bag(path) -> BagContents:
    """Counts per topic, the stamps of the stamped topics and the episode statuses of a bag."""
    from herd_sim.bag.reader import iter_raw

    c = BagContents()
    decode = None
    for raw in iter_raw(path):
        c.counts[raw.topic] = c.counts.get(raw.topic, 0) + 1
        if raw.topic in STAMPED:
            st = stamp_of(raw.data)
            per = c.stamps.setdefault(raw.topic, {})
            per[st] = per.get(st, 0) + 1
        elif raw.topic == EPISODE_TOPIC:
            if decode is None:
                from diagnostic_msgs.msg import DiagnosticStatus
                from rclpy.serialization import deserialize_message

                decode = lambda data: deserialize_message(data, DiagnosticStatus)  # noqa: E731
            msg = decode(raw.data)
            c.statuses.append((raw.log_time_ns, {kv.key: kv.value for kv in msg.values}))
    return c


def _int(v, key: str) -> int:
    try:
        return int(v.get(key, 0))
    except (TypeError, ValueError):
        return 0


def check_bag(bag: BagContents, episodes: list[dict], mode: str,
              partial: bool = False) -> tuple[list[dict], list[str]]:
    """Messages per topic in the bag against what the simulator's own counts imply (rows of
    topic, bag, expected, ok, note) and the failures (one line each).

    ``partial``: the run was cut short (interrupted, timed out, a process died): only its
    finished ``episodes`` are checked, so the messages of the episode that was running (states
    after the last finished one, its start status, map, goal, markers, controller status) are
    left out, and the answers are checked by stamp only."""
    rows, failures = [], []
    n = len(episodes)
    expected = episode_stamps(episodes)
    last = max((e["final"] for e in expected), default=-1)
    if partial:
        bag = BagContents(counts=dict(bag.counts), statuses=bag.statuses,
                          stamps={t: {s: k for s, k in per.items() if s is not None and s <= last}
                                  for t, per in bag.stamps.items()})
        for t, per in bag.stamps.items():
            bag.counts[t] = sum(per.values())
    for e, v in zip(expected, episodes):
        said = _int(v, "decisions")
        if "decisions" in v and said != e["decisions"]:
            failures.append(f"episode {e['episode'] + 1}: the simulator counts {said} decisions, its "
                            f"{v['steps']} steps imply {e['decisions']}")
    want = {s for e in expected for s in e["states"]}
    sent = sum(_int(v, "states_sent") for v in episodes)
    for topic in STATE_TOPICS:
        got = bag.stamps.get(topic, {})
        count = bag.counts.get(topic, 0)
        missing = sorted(want - set(got))
        extra = sorted(set(got) - want)
        ok = not missing and not extra and count == sent
        note = []
        if missing:
            note.append(f"{len(missing)} states missing (first at {missing[0] / 1e9:.3f} s sim time)")
        if extra:
            note.append(f"{len(extra)} unexpected stamps")
        if count != sent:
            note.append(f"{count} messages, the simulator sent {sent}")
        rows.append({"topic": topic, "bag": count, "expected": sent, "ok": ok,
                     "note": "; ".join(note) or f"{len(want)} states, every stamp once or re-sent"})
        if not ok:
            failures.append(f"{topic}: {'; '.join(note)}")
    forces = bag.stamps.get(FORCE_TOPIC, {})
    fcount = bag.counts.get(FORCE_TOPIC, 0)
    received = sum(_int(v, "answers_received") for v in episodes)
    excess = fcount - received
    if mode == "lockstep":
        missed = sum(_int(v, "missed_decisions") for v in episodes)
        asked = {s for e in expected for s in e["asked"]}
        unanswered = sorted(asked - set(forces))
        ok = (partial or (fcount >= received and excess <= 1)) and len(unanswered) <= missed
        note = f"{len(asked)} decisions, {len(asked) - len(unanswered)} answered in the bag"
        if len(unanswered) > missed:
            note += f"; {len(unanswered) - missed} answers missing (first to the state at {unanswered[0] / 1e9:.3f} s)"
    else:
        # Realtime: the simulator never waits, so a state can go unanswered (the controller
        # still busy, or waiting for its field at an episode's start): counted, not a loss.
        asked = {s for e in expected for s in e["asked"]}
        answered = len(asked & set(forces))
        ok = fcount >= received
        note = (f"{received} taken by the simulator; {answered} of the {len(asked)} states that asked for an "
                f"answer have one in the bag")
    note += (f"; {excess} more than the simulator took (after its last episode)" if excess > 0
             else f"; {-excess} answers the simulator took are not in the bag" if excess < 0 else "")
    if partial and mode == "realtime":
        ok = True  # by stamp alone nothing tells an answer the simulator took from one it did not
    rows.append({"topic": FORCE_TOPIC, "bag": fcount, "expected": "-" if partial else f">= {received}" + (
        f", <= {received + 1}" if mode == "lockstep" else ""), "ok": ok, "note": note})
    if not ok:
        failures.append(f"{FORCE_TOPIC}: {note}")
    sub = bag.counts.get(SUBGOAL_TOPIC, 0)
    rows.append({"topic": SUBGOAL_TOPIC, "bag": sub, "expected": "-", "ok": True,
                 "note": "one per answer with a sub-goal (not checked)"})
    ep_count = bag.counts.get(EPISODE_TOPIC, 0)
    # (cut short: no 'finished', maybe the start of the episode that was running)
    ok = ep_count == 2 * n + 1 if not partial else 2 * n <= ep_count <= 2 * n + 1
    rows.append({"topic": EPISODE_TOPIC, "bag": ep_count, "expected": 2 * n + 1, "ok": ok,
                 "note": "a start and an end status per episode, one 'finished'"})
    if not ok:
        failures.append(f"{EPISODE_TOPIC}: {ep_count} messages, expected {2 * n + 1}")
    for topic in PER_EPISODE_TOPICS:
        count = bag.counts.get(topic, 0)
        want, note = n, "one per episode"
        if topic == STATUS_TOPIC and mode == "realtime":
            # The controller says its status with its first answer of an episode; in realtime an
            # episode can end before the controller answers any of its states (waiting for its
            # field): one per episode with an answer in the bag.
            want = sum(1 for e in expected if any(s in forces for s in e["states"]))
            note = "one per episode the controller answered in"
        ok = count == want or (partial and count == want + 1)
        rows.append({"topic": topic, "bag": count, "expected": want, "ok": ok, "note": note})
        if not ok:
            failures.append(f"{topic}: {count} messages, expected {want} ({note})")
    for topic in sorted(set(bag.counts) - set(STATE_TOPICS) - {FORCE_TOPIC, SUBGOAL_TOPIC, EPISODE_TOPIC}
                        - set(PER_EPISODE_TOPICS)):
        rows.append({"topic": topic, "bag": bag.counts[topic], "expected": "-", "ok": True, "note": "not checked"})
    return rows, failures


def wall_stats(statuses: list[tuple[int, dict]], warmup: int, ratio_bound: float) -> dict:
    """Wall time per episode from the episode statuses' log times (ns): each episode's start
    ('running') to its end status; the median of the last tenth against the first tenth after
    the warm-up."""
    starts, ends = {}, {}
    for log_ns, v in statuses:
        if "episode" not in v or v.get("status") == "finished":
            continue
        ep = int(v["episode"])
        (starts if v.get("status") == "running" else ends).setdefault(ep, (log_ns, v))
    eps = sorted(set(starts) & set(ends))
    per = [{"episode": ep, "wall_s": (ends[ep][0] - starts[ep][0]) / 1e9,
            "decisions": _int(ends[ep][1], "decisions")} for ep in eps]
    if not per:
        return {"episodes": 0, "per_episode": [], "stable": False}
    walls = [p["wall_s"] for p in per]
    after = [p for p in per if p["episode"] >= warmup] or per
    k = max(1, len(after) // 10)
    first, last = _median(p["wall_s"] for p in after[:k]), _median(p["wall_s"] for p in after[-k:])
    ratio = last / first if first > 0 else float("inf")
    cycles = [(ends[b][0] - ends[a][0]) / 1e9 for a, b in zip(eps, eps[1:]) if b == a + 1]
    rates = [(p["decisions"] / p["wall_s"]) for p in per if p["wall_s"] > 0 and p["decisions"]]
    return {"episodes": len(per), "median_s": _median(walls), "p95_s": percentile(walls, 0.95),
            "max_s": max(walls), "min_s": min(walls),
            "cycle_median_s": _median(cycles), "decisions_per_s_median": _median(rates),
            "first_tenth_median_s": first, "last_tenth_median_s": last, "ratio": ratio,
            "trend_ms_per_100_episodes": (1e5 * slope([p["episode"] for p in after], [p["wall_s"] for p in after])
                                          if len(after) >= 10 else None),
            "stable": ratio <= ratio_bound, "per_episode": per}


# ---------------------------------------------------------------------------------------------
# the run


def bringup_command(args, out: Path, bag: Path) -> list[str]:
    cmd = [sys.executable, "-m", "herd_sim.bringup", "--controller", args.controller, "--scenario", args.scenario,
           "--seed", str(args.seed), "--episodes", str(args.episodes), "--max-steps", str(args.max_steps),
           "--mode", args.mode, "--record", str(bag), "--out", str(out / "stack"), "--timeout", str(args.timeout)]
    if args.mode == "realtime":
        cmd += ["--realtime-factor", str(args.realtime_factor)]
    if not args.planner:
        cmd.append("--no-planner")
    if args.domain_id is not None:
        cmd += ["--domain-id", str(args.domain_id)]
    for item in args.param:
        cmd += ["--param", item]
    return cmd


class _Reader(threading.Thread):
    """The bring-up's stdout, line by line, into a log file; counts its episode rows."""

    def __init__(self, stream, log: Path, echo: bool):
        super().__init__(daemon=True)
        self.stream, self.log, self.echo = stream, log, echo
        self.rows = 0
        self.lines: list[str] = []

    def run(self):
        with open(self.log, "w") as f:
            for line in self.stream:
                f.write(line)
                f.flush()
                if _ROW.match(line):
                    self.rows += 1
                else:
                    self.lines.append(line.rstrip("\n"))
                if self.echo:
                    print(f"  | {line.rstrip()}", flush=True)


def _sample(names_pids: dict[str, int]) -> dict:
    rss = {}
    for name, pid in names_pids.items():
        b = rss_bytes(pid)
        if b is not None:
            rss[name] = b
    return rss


def run(args) -> int:
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    bag = Path(args.record) if args.record else out / "run.mcap"
    stack_dir = out / "stack"
    stack_dir.mkdir(parents=True, exist_ok=True)
    (stack_dir / "pids.json").unlink(missing_ok=True)
    cmd = bringup_command(args, out, bag)
    command = "python -m herd_sim.soak " + " ".join(shlex.quote(a) for a in args.argv)
    print(f"soak: {args.episodes} {args.mode} episode(s)"
          + (f" at {args.realtime_factor:g}x" if args.mode == "realtime" else "")
          + f" of {args.controller} on {args.scenario} (max {args.max_steps} steps), {args.burners} burner(s), "
            f"RSS every {args.rss_period:g} s; out {out}", flush=True)
    interrupted = {"flag": False}

    def on_signal(signum, frame):
        interrupted["flag"] = True

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    burners: list[subprocess.Popen] = []
    tracked: dict[str, tuple[int, str | None]] = {}
    samples: list[Sample] = []
    t0 = time.monotonic()
    load0 = os.getloadavg()[0]
    status = "ok"
    rc = None
    try:
        burners = start_burners(args.burners)
        for i, b in enumerate(burners):
            tracked[f"burner{i + 1}"] = (b.pid, start_time(b.pid))
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        with open(out / "bringup.stderr.log", "w") as err:
            proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=err, text=True, env=env,
                                    start_new_session=True)
        tracked["bringup"] = (proc.pid, start_time(proc.pid))
        reader = _Reader(proc.stdout, out / "bringup.log", args.verbose)
        reader.start()
        pids = {"bringup": proc.pid}
        deadline = t0 + args.timeout + 60.0  # the bring-up stops itself at --timeout
        next_sample, next_progress = t0, max(1, args.episodes // 20)
        stop_sent = None
        while proc.poll() is None:
            now = time.monotonic()
            if now >= next_sample:
                try:
                    children = json.loads((stack_dir / "pids.json").read_text())
                except (OSError, ValueError):
                    children = {}
                for name, pid in children.items():
                    if name not in pids:
                        pids[name] = int(pid)
                        tracked[name] = (int(pid), start_time(int(pid)))
                samples.append(Sample(now - t0, reader.rows, _sample(pids), os.getloadavg()[0]))
                next_sample += args.rss_period
                if next_sample < now:
                    next_sample = now + args.rss_period
            if reader.rows >= next_progress:
                last = samples[-1].rss if samples else {}
                print(f"soak: {reader.rows}/{args.episodes} episodes, {now - t0:.0f} s; RSS MB "
                      + ", ".join(f"{n} {b / 2**20:.0f}" for n, b in sorted(last.items())), flush=True)
                next_progress += max(1, args.episodes // 20)
            if interrupted["flag"] and stop_sent is None:
                print("soak: interrupted: stopping the stack", flush=True)
                status = "interrupted"
                stop_sent = now
                proc.send_signal(signal.SIGINT)
            if now > deadline and stop_sent is None:
                print(f"soak: the bring-up ran past its timeout ({args.timeout:.0f} s): stopping it", flush=True)
                status = "timeout"
                stop_sent = now
                proc.send_signal(signal.SIGINT)
            if stop_sent is not None and now - stop_sent > 30.0:
                proc.kill()
                break
            time.sleep(min(0.05, args.rss_period / 4))
        rc = proc.wait()
        reader.join(timeout=10)
    finally:
        stop_burners(burners)
        left = _left_behind(tracked)
        for s, h in old.items():
            signal.signal(s, h)
    wall = time.monotonic() - t0
    if status == "ok" and rc != 0:
        status = f"bring-up exit {rc}"
    report = analyse(args, out, bag, samples, wall, rc, status, left, command, load0)
    write_report(out, report)
    for line in report["failures"]:
        print(f"soak: FAILED: {line}", file=sys.stderr, flush=True)
    print(f"soak: {report['verdict']}; report {out / 'soak.md'}", flush=True)
    if status == "interrupted":
        return EXIT_INTERRUPTED
    if report["run_failed"]:
        return EXIT_RUN
    return EXIT_GUARANTEE if report["failures"] else EXIT_OK


def _left_behind(tracked: dict[str, tuple[int, str | None]], timeout: float = 10.0) -> list[str]:
    """Names of tracked processes still running after ``timeout``; those are then SIGKILLed (by
    pid) so that the soak leaves nothing, and reported."""
    end = time.monotonic() + timeout
    while True:
        left = [n for n, (pid, st) in tracked.items() if running(pid, st)]
        if not left or time.monotonic() > end:
            break
        time.sleep(0.1)
    for name in left:
        pid, _ = tracked[name]
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    return [f"{n} (pid {tracked[n][0]})" for n in left]


def analyse(args, out: Path, bag: Path, samples: list[Sample], wall: float, rc, status: str,
            left: list[str], command: str, load0: float) -> dict:
    failures: list[str] = []
    run_failed = status != "ok"
    if run_failed:
        failures.append(f"the run failed: {status} (logs in {out / 'stack'}, {out / 'bringup.log'}, "
                        f"{out / 'bringup.stderr.log'})")
    summary_path = out / "stack" / "summary.json"
    try:
        summary = json.loads(summary_path.read_text())
        episodes = sorted(summary["episodes"], key=lambda v: int(v["episode"]))
    except (OSError, ValueError, KeyError) as err:
        episodes = []
        run_failed = True
        failures.append(f"no readable {summary_path}: {err}")
    n = len(episodes)
    if n != args.episodes and not run_failed:
        failures.append(f"{n} of {args.episodes} episodes finished")
    statuses: dict[str, int] = {}
    for v in episodes:
        statuses[v["status"]] = statuses.get(v["status"], 0) + 1
    totals = {k: sum(_int(v, k) for v in episodes)
              for k in ("missed_decisions", "refused_answers", "resent_states", "rejected_forces", "decisions",
                        "states_sent", "answers_received", "deadline_misses")}
    totals["steps"] = sum(_int(v, "steps") for v in episodes)
    lateness = [float(v.get("max_lateness_ms", 0) or 0) for v in episodes]
    deadline = {"episodes_with_misses": sum(_int(v, "deadline_misses") > 0 for v in episodes),
                "max_per_episode": max((_int(v, "deadline_misses") for v in episodes), default=0),
                "max_lateness_ms": max(lateness, default=0.0),
                "median_max_lateness_ms": _median(lateness) if lateness else 0.0,
                "period_ms": (5 * 0.05 / args.realtime_factor * 1e3) if args.mode == "realtime" else None}
    if episodes:
        fs, dt = int(episodes[0].get("frame_skip", 5)), float(episodes[0].get("dt", 0.05))
        if args.mode == "realtime":
            deadline["period_ms"] = fs * dt / args.realtime_factor * 1e3
        deadline["miss_rate"] = totals["deadline_misses"] / max(1, totals["decisions"] + totals["deadline_misses"])
    if args.mode == "lockstep" and totals["missed_decisions"]:
        failures.append(f"{totals['missed_decisions']} missed decisions in "
                        f"{sum(_int(v, 'missed_decisions') > 0 for v in episodes)} episode(s)")
    topics_rows, wall_info, bag_report_info = [], {"episodes": 0, "per_episode": [], "stable": None}, {}
    if bag.exists() and episodes:
        try:
            contents = read_bag(bag)
        except Exception as err:  # a BagError, or worse: reported, not raised
            failures.append(f"the bag {bag} does not read: {err}")
            contents = None
        if contents is not None:
            topics_rows, bag_failures = check_bag(contents, episodes, args.mode, partial=run_failed)
            failures += bag_failures
            wall_info = wall_stats(contents.statuses, args.warmup, args.wall_ratio_bound)
            if wall_info["episodes"] and not wall_info["stable"]:
                failures.append(f"wall time per episode not stable: median {wall_info['last_tenth_median_s']:.3f} s "
                                f"in the last tenth, {wall_info['first_tenth_median_s']:.3f} s in the first tenth "
                                f"after the warm-up (x{wall_info['ratio']:.2f} > x{args.wall_ratio_bound:g})")
        if args.bag_report and contents is not None:
            bag_report_info = _bag_report(bag, n, failures, partial=run_failed)
    elif episodes:
        failures.append(f"no bag at {bag}")
    rss = rss_stats(samples, args.warmup, args.rss_bound_mb, args.episodes) if samples else {}
    for name, r in rss.items():
        if not r["within_bound"]:
            failures.append(f"RSS of {name} grew {r['growth_mb']:.2f} MB after the warm-up "
                            f"({r['baseline_mb']:.1f} -> {r['end_mb']:.1f} MB; bound {args.rss_bound_mb:g} MB; "
                            f"{_signed(r['slope_mb_per_100_episodes'])} MB per 100 episodes)")
    if left:
        failures.append(f"processes left behind (killed now): {', '.join(left)}")
    loads = [s.load for s in samples]
    verdict = ("every guarantee holds" if not failures else
               f"{len(failures)} failure(s)" + (" (the run itself failed)" if run_failed else ""))
    return {"command": command, "bringup_exit": rc, "status": status, "run_failed": run_failed,
            "verdict": verdict, "failures": failures,
            "options": {k: v for k, v in vars(args).items() if k != "argv"},
            "machine": {"cpus": os.cpu_count(), "load_start": load0,
                        "load_mean": (sum(loads) / len(loads)) if loads else None,
                        "load_max": max(loads) if loads else None},
            "wall_s": wall, "episodes": n, "statuses": statuses, "totals": totals, "deadline": deadline,
            "topics": topics_rows, "bag": str(bag), "bag_bytes": bag.stat().st_size if bag.exists() else None,
            "bag_report": bag_report_info, "rss": rss, "wall": wall_info,
            "rss_samples": [{"t": s.t, "episodes": s.episodes, "load": s.load,
                             "rss_mb": {k: round(v / 2**20, 3) for k, v in s.rss.items()}} for s in samples]}


def _bag_report(bag: Path, n: int, failures: list[str], partial: bool = False) -> dict:
    """``bag_report``'s own split and comparison: N episodes, each agreeing with its summary
    (``partial``: and maybe the episode that was running when the run was cut short, without)."""
    from herd_sim.bag.errors import BagError
    from herd_sim.bag.report import report_bag

    t = time.monotonic()
    try:
        rep = report_bag(bag)
    except BagError as err:
        failures.append(f"bag_report: {err}")
        return {"error": str(err)}
    episodes = rep.episodes
    if partial and len(episodes) == n + 1 and episodes[-1].agrees is None:
        episodes = episodes[:-1]
    disagree = [e for e in episodes if e.agrees is not True]
    if len(episodes) != n:
        failures.append(f"bag_report finds {len(episodes)} episodes in the bag, the run had {n}")
    for e in disagree[:5]:
        failures.append(f"bag_report: episode {e.episode} " + ("has no summary in the bag" if e.agrees is None
                                                                else "; ".join(e.disagreements)))
    if len(disagree) > 5:
        failures.append(f"bag_report: {len(disagree) - 5} more episodes disagree")
    return {"episodes": len(episodes), "agree": len(episodes) - len(disagree),
            "resent_states": rep.resent_states, "warnings": rep.warnings, "seconds": time.monotonic() - t}


# ---------------------------------------------------------------------------------------------
# report


def _f(v, digits=3) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "-"
    return f"{v:.{digits}f}" if isinstance(v, float) else str(v)


def _signed(v) -> str:
    return "-" if v is None else f"{v:+.2f}"


def markdown(r: dict) -> str:
    o = r["options"]
    mode = o["mode"] + (f" {o['realtime_factor']:g}x" if o["mode"] == "realtime" else "")
    lines = [f"# Soak: {r['episodes']} {mode} episodes of {o['controller']} on {o['scenario']}", "",
             f"`{r['command']}`", "",
             f"**{r['verdict']}.** Wall {r['wall_s']:.0f} s; bring-up exit {r['bringup_exit']}; "
             f"{o['burners']} burner(s); {r['machine']['cpus']} CPUs, load average {_f(r['machine']['load_start'], 2)} "
             f"at the start, mean {_f(r['machine']['load_mean'], 2)}, max {_f(r['machine']['load_max'], 2)}.", ""]
    if r["failures"]:
        lines += ["## Failures", ""] + [f"- {f}" for f in r["failures"]] + [""]
    t = r["totals"]
    lines += ["## Episodes", "",
              f"- statuses: {', '.join(f'{k} {v}' for k, v in sorted(r['statuses'].items())) or '-'}",
              f"- decisions {t['decisions']}, steps {t['steps']}, states sent {t['states_sent']}, answers received "
              f"{t['answers_received']}",
              f"- missed decisions {t['missed_decisions']}, refused answers {t['refused_answers']}, re-sent states "
              f"{t['resent_states']}, rejected forces {t['rejected_forces']}"]
    if o["mode"] == "realtime":
        d = r["deadline"]
        lines.append(f"- deadline misses {t['deadline_misses']} (slots of {_f(d['period_ms'], 1)} ms passed over; "
                     f"{_f(100 * d.get('miss_rate', 0.0), 2)} % of the slots) in {d['episodes_with_misses']} "
                     f"episode(s), at most {d['max_per_episode']} in one; largest lateness of a decision "
                     f"{_f(d['max_lateness_ms'], 1)} ms (median of the episodes' largest {_f(d['median_max_lateness_ms'], 1)} ms)")
    lines += ["", "## Messages in the bag against the simulator's counts", "",
              f"Bag {r['bag']} ({_f((r['bag_bytes'] or 0) / 2**20, 1)} MB).", "",
              "| topic | bag | expected | ok | note |", "| --- | ---: | ---: | --- | --- |"]
    lines += [f"| `{row['topic']}` | {row['bag']} | {row['expected']} | {'yes' if row['ok'] else '**no**'} | "
              f"{row['note']} |" for row in r["topics"]]
    br = r["bag_report"]
    if br:
        lines += ["", f"bag_report: {br.get('episodes', '-')} episodes, {br.get('agree', '-')} agree with the "
                      f"simulator's summary (success, steps, paths); {_f(br.get('seconds'), 1)} s."]
    lines += ["", f"## Memory (RSS, MB; warm-up {o['warmup']} episodes, bound {o['rss_bound_mb']:g} MB growth)", "",
              "| process | samples | first | max | last | after warm-up | end | growth | per 100 episodes |",
              "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for name, s in r["rss"].items():
        lines.append(f"| {name} | {s['samples']} | {s['first_mb']:.1f} | {s['max_mb']:.1f} | {s['last_mb']:.1f} | "
                     f"{s['baseline_mb']:.1f} | {s['end_mb']:.1f} | {'' if s['within_bound'] else '**'}"
                     f"{s['growth_mb']:+.1f}{'' if s['within_bound'] else '**'} | "
                     f"{_signed(s['slope_mb_per_100_episodes'])} |")
    w = r["wall"]
    if w.get("episodes"):
        lines += ["", "## Wall time per episode (s; the bag's start and end status of each)", "",
                  f"- median {w['median_s']:.3f}, p95 {w['p95_s']:.3f}, min {w['min_s']:.3f}, max {w['max_s']:.3f}; "
                  f"end to end {_f(w['cycle_median_s'])} (median); {_f(w['decisions_per_s_median'], 1)} decisions/s "
                  f"(median)",
                  f"- first tenth after the warm-up {w['first_tenth_median_s']:.3f}, last tenth "
                  f"{w['last_tenth_median_s']:.3f} (x{w['ratio']:.2f}; bound x{o['wall_ratio_bound']:g}); trend "
                  + ("- (fewer than 10 episodes after the warm-up)" if w["trend_ms_per_100_episodes"] is None
                     else f"{w['trend_ms_per_100_episodes']:+.1f} ms per 100 episodes")]
    return "\n".join(lines) + "\n"


def write_report(out: Path, report: dict) -> None:
    (out / "soak.json").write_text(json.dumps(report, indent=1, default=float) + "\n")
    (out / "soak.md").write_text(markdown(report))


# ---------------------------------------------------------------------------------------------
# command line


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="soak", description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--episodes", type=int, default=1000, help="episodes in one run (default 1000)")
    ap.add_argument("--scenario", default="open", help="scene kind (default open)")
    ap.add_argument("--seed", type=int, default=0, help="seed of the first episode")
    ap.add_argument("--max-steps", type=int, default=200, help="episode step limit (default 200: 40 decisions)")
    ap.add_argument("--controller", default="simple", help="an installed controller (default simple)")
    ap.add_argument("--param", action="append", default=[], metavar="NAME:=VALUE",
                    help="a parameter of the controller node (repeatable)")
    ap.add_argument("--planner", action=argparse.BooleanOptionalAction, default=True,
                    help="with the planner node (default), or --no-planner")
    ap.add_argument("--mode", choices=("lockstep", "realtime"), default="lockstep")
    ap.add_argument("--realtime-factor", type=float, default=None, metavar="F",
                    help="realtime mode: simulated seconds per wall second, 0.01..100 (default 1)")
    ap.add_argument("--burners", type=int, default=0, metavar="K",
                    help="K busy-loop processes beside the stack (killed at the end)")
    ap.add_argument("--out", default="out/soak/run", help="report, logs and bag (default out/soak/run)")
    ap.add_argument("--record", default=None, help="the bag (default OUT/run.mcap)")
    ap.add_argument("--rss-period", type=float, default=1.0, metavar="S", help="RSS sampling period (default 1 s)")
    ap.add_argument("--rss-bound-mb", type=float, default=DEFAULT_RSS_BOUND_MB,
                    help=f"largest RSS growth of a process after the warm-up (default {DEFAULT_RSS_BOUND_MB:g} MB)")
    ap.add_argument("--warmup", type=int, default=None, metavar="EPISODES",
                    help="episodes before the memory and wall-time baselines (default a tenth, 5..50)")
    ap.add_argument("--wall-ratio-bound", type=float, default=DEFAULT_WALL_RATIO_BOUND,
                    help="largest ratio of the last tenth's median episode wall time to the first tenth's "
                         f"(default {DEFAULT_WALL_RATIO_BOUND:g})")
    ap.add_argument("--bag-report", action=argparse.BooleanOptionalAction, default=True,
                    help="also run bag_report's per-episode comparison (default on)")
    ap.add_argument("--timeout", type=float, default=None, metavar="S",
                    help="wall seconds for the bring-up (default 120 + 10 per episode)")
    ap.add_argument("--domain-id", type=int, default=None, help="ROS_DOMAIN_ID (default: inherited)")
    ap.add_argument("--verbose", action="store_true", help="echo the bring-up's output")
    return ap


def parse(argv: list[str] | None) -> argparse.Namespace:
    from herd_sim.controllers import available
    from herd_sim.scenarios import SCENARIOS

    ap = parser()
    argv = list(sys.argv[1:] if argv is None else argv)
    args = ap.parse_args(argv)
    args.argv = argv
    if args.episodes < 1:
        ap.error(f"--episodes must be >= 1, got {args.episodes}")
    if args.max_steps < 1:
        ap.error(f"--max-steps must be >= 1, got {args.max_steps}")
    if args.scenario not in SCENARIOS:
        ap.error(f"--scenario {args.scenario!r} is not one of {', '.join(SCENARIOS)}")
    installed = available()
    if args.controller not in installed:
        ap.error(f"--controller {args.controller!r} is not installed; installed: {', '.join(installed)}")
    if args.realtime_factor is not None and args.mode != "realtime":
        ap.error("--realtime-factor needs --mode realtime")
    if args.mode == "realtime":
        if args.realtime_factor is None:
            args.realtime_factor = 1.0
        if not 0.01 <= args.realtime_factor <= 100.0:  # also refuses NaN
            ap.error(f"--realtime-factor must be in [0.01, 100], got {args.realtime_factor}")
    if not 0 <= args.burners <= 64:
        ap.error(f"--burners must be in [0, 64], got {args.burners}")
    if not (args.rss_period > 0 and math.isfinite(args.rss_period)) or args.rss_period > 60:
        ap.error(f"--rss-period must be in (0, 60] s, got {args.rss_period}")
    if not (args.rss_bound_mb >= 0 and math.isfinite(args.rss_bound_mb)):
        ap.error(f"--rss-bound-mb must be a finite number >= 0, got {args.rss_bound_mb}")
    if not (args.wall_ratio_bound >= 1 and math.isfinite(args.wall_ratio_bound)):
        ap.error(f"--wall-ratio-bound must be a finite number >= 1, got {args.wall_ratio_bound}")
    if args.warmup is None:
        args.warmup = default_warmup(args.episodes)
    elif not 0 <= args.warmup < args.episodes:
        ap.error(f"--warmup must be in [0, episodes - 1] = [0, {args.episodes - 1}], got {args.warmup}")
    if args.timeout is None:
        args.timeout = 120.0 + 10.0 * args.episodes
    elif not (args.timeout > 0 and math.isfinite(args.timeout)):
        ap.error(f"--timeout must be a positive number of seconds, got {args.timeout}")
    if args.domain_id is not None and not 0 <= args.domain_id <= 232:
        ap.error(f"--domain-id must be in [0, 232] (Fast DDS), got {args.domain_id}")
    for item in args.param:
        if ":=" not in item or item.startswith(":="):
            ap.error(f"--param takes NAME:=VALUE, got {item!r}")
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        ap.error(f"--out {str(out)!r} exists and is not a directory")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        ap.error(f"--out {str(out)!r} cannot be created: {err.strerror}")
    if not os.access(out, os.W_OK):
        ap.error(f"--out {str(out)!r} is not writable")
    return args


def main(argv: list[str] | None = None) -> int:
    args = parse(argv)
    return run(args)


if __name__ == "__main__":
    sys.exit(main())
