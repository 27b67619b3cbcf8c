"""``armctl replay``: re-drive a log's recorded pressure commands through a backend.

The recorded ``/pressure/command`` samples become a :class:`Schedule`
(:mod:`armctl.replay.schedule`) that :func:`armctl.runner.engine.run_schedule` runs
exactly like ``armctl run`` does a protocol: absolute deadlines at ``rate * speed`` Hz, the
recorded interlock limit (the log's ``run`` metadata ``max_pressure_kpa``), the same safe
state on every exit, a new log with every topic of a run. The new log names its source
(metadata ``replay``: path, SHA-256, window, speed) and the report gives the timing error the
replay achieved: the runner's lateness statistics and, read back from the new log, the
achieved sample times against the schedule and against the recorded ones (scaled by speed).

On the fake backend the simulated regulators run at the source run's simulation speed times
``--rate`` (unless ``--backend-opt time_scale=...`` says otherwise), so a time-scaled run
replays with the same physics.

Limits: before anything moves (and in the dry run, which reports exactly what the replay
would do) everything the replay will send is checked with the same rules as ``armctl run``
(:mod:`armctl.replay.envelope`): the recorded interlock limit and the regulators' range, the
slew limit (the recorded protocol's, else the rig's ``default_max_slew_kpa_s``) on ramps and
jumps with venting exempt, ``max_step_kpa``, the arm's calibrated range, and the rule that
motion faster than protocol time (the log's own ``--time-scale`` divided by ``--rate``) is for
the fake backend only. A violation is exit 2 naming the first offending sample. A serial
backend's exchange must fit the replay's sample period (checked before any file exists). The
replay starts vented: when the first replayed command is not 0 kPa, a ramp-in at the slew
limit is added (and between loops, from the last command back to the first).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from armctl.analysis.logdata import load_run, recorded_arm, skipped_summary
from armctl.digest import sha256_file
from armctl.errors import InputError
from armctl.hal.base import Paced
from armctl.hal.registry import backend_class, create_backend
from armctl.hal.rig import load_rig
from armctl.outputs import check_output
from armctl.replay import envelope as ev
from armctl.replay.schedule import Recorded, schedule_from_recorded
from armctl.runner.session import RunSession
from armctl.runner.setup import backend_options, default_tracker, free_out_path
from armctl.trackers import make_tracker

RATE_MIN, RATE_MAX = 0.1, 10.0


def _protocol_limits(log: Any) -> dict[str, Any]:
    """``limits`` of the protocol attached to the log (best effort, {} if none)."""
    import yaml  # lazy: yaml, only for the recorded arm/rig attachments

    for a in log.attachments():
        name = a.name.lower()
        if "protocol" in name and name.endswith((".yaml", ".yml")):
            try:
                data = yaml.safe_load(a.text())
            except yaml.YAMLError:
                continue
            if isinstance(data, dict) and isinstance(data.get("limits"), dict):
                return dict(data["limits"])
    return {}


def _positive(x: Any) -> float | None:
    """A positive finite number from metadata (a JSON string or a number), else None."""
    if isinstance(x, str):
        try:
            x = json.loads(x) if x.strip() else None
        except ValueError:
            return None
    if isinstance(x, bool) or not isinstance(x, (int, float)):
        return None
    v = float(x)
    return v if np.isfinite(v) and v > 0 else None


def recorded_limits(data: Any, log: Any) -> dict[str, Any]:
    """The recorded run's limits: ``max_pressure_kpa`` (per channel), ``max_slew_kpa_s`` and
    ``max_step_kpa`` (None where the run had none) and ``from`` (where they were read)."""
    run = data.metadata.get("run", {})
    lim = _protocol_limits(log)
    slew = _positive(run.get("max_slew_kpa_s"))
    slew_from = str(run.get("max_slew_from") or "the recorded run's limit") if slew else None
    if slew is None:
        slew = _positive(lim.get("max_slew_kpa_s"))
        slew_from = "limits.max_slew_kpa_s of the recorded protocol" if slew else None
    step = _positive(run.get("max_step_kpa"))
    if step is None:
        step = _positive(lim.get("max_step_kpa"))
    out: dict[str, Any] = {"max_slew_kpa_s": slew, "max_slew_from": slew_from, "max_step_kpa": step}
    raw = run.get("max_pressure_kpa")
    if raw:
        try:
            vals = json.loads(raw) if isinstance(raw, str) else raw
            arr = np.broadcast_to(np.asarray(vals, dtype=float), (data.n_channels,)).copy()
            if np.isfinite(arr).all():
                return {**out, "max_pressure_kpa": arr, "from": "log metadata run.max_pressure_kpa"}
        except (ValueError, TypeError):
            pass
    mp = lim.get("max_pressure_kpa")
    if isinstance(mp, (int, float)) and not isinstance(mp, bool):
        arr = np.full(data.n_channels, float(mp))
        return {**out, "max_pressure_kpa": arr, "from": "attached protocol limits"}
    raise InputError(
        "the log records no pressure limit (no run.max_pressure_kpa metadata and no attached "
        "protocol limits): refusing to replay without the recorded interlock",
        file=data.path,
    )


def recorded_time_scale(data: Any) -> float:
    """The recorded run's protocol time scale (``run --time-scale``; a replay records the one
    it ran at); 1 for logs that name none."""
    v = _positive(data.metadata.get("run", {}).get("time_scale"))
    return 1.0 if v is None else v


def _recorded(data: Any) -> Any:
    steps = [s for s in data.steps if int(s.get("step_index", 0)) >= 0]
    return Recorded(
        sample=data.command.sample,
        t_mono_ns=data.command.t_mono_ns,
        step_index=data.command_step,
        kpa=data.command.values,
        step_samples=np.array([int(s.get("sample", 0)) for s in steps], dtype=np.int64),
        steps=steps,
        capture_samples={int(c.get("sample", 0)): c for c in data.captures},
    )


def _recorded_fake_time_scale(data: Any) -> float:
    """The source run's fake-rig ``time_scale`` option (1 if it used none or other hardware)."""
    run = data.metadata.get("run", {})
    try:
        desc = json.loads(run.get("backend_description") or "{}")
        ts = float((desc.get("options") or {}).get("time_scale", 1.0))
    except (ValueError, TypeError, AttributeError):
        return 1.0
    return ts if np.isfinite(ts) and ts > 0 and desc.get("backend") == "fake" else 1.0


MAX_LOOPS = 10_000  # --loop at most: a longer replay is a longer window


def check_rate(rate: float) -> float:
    r = float(rate)
    if not (np.isfinite(r) and RATE_MIN <= r <= RATE_MAX):
        raise InputError(
            f"must be between {RATE_MIN:g} and {RATE_MAX:g}, got {rate!r}", field="--rate"
        )
    return r


def plan_replay(
    src: str | Path,
    *,
    rate: float = 1.0,
    start_s: float | None = None,
    end_s: float | None = None,
    loop: int = 1,
    rig: str | Path | None = None,
) -> dict[str, Any]:
    """Read the log and build the replay schedule with its limits. Touches no hardware; the
    envelope (:func:`check_envelope`) needs the backend and the arm besides."""
    speed = check_rate(rate)
    if not 1 <= loop <= MAX_LOOPS:  # each loop is planned (1e9 loops never ended)
        raise InputError(f"must be 1 to {MAX_LOOPS}, got {loop}", field="--loop")
    for name, v in (("--start", start_s), ("--end", end_s)):
        if v is not None and not (np.isfinite(v) and v >= 0):
            raise InputError(f"must be a time >= 0 s, got {v!r}", field=name)
    if start_s is not None and end_s is not None and end_s <= start_s:
        raise InputError(
            f"--end ({end_s:g} s) must be after --start ({start_s:g} s)", field="--end"
        )
    p = Path(src)
    data, log = load_run(p, want_state=False, want_markers=False, want_measured=False)
    if len(data.command) == 0:
        raise InputError(
            "the log holds no pressure command to replay"
            + (f" ({data.error})" if data.error else ""),
            file=str(p),
        )
    the_rig = load_rig(rig, n_channels=data.n_channels)
    sha = sha256_file(p)
    limits = recorded_limits(data, log)
    warnings: list[str] = []
    if limits["max_slew_kpa_s"] is None:
        limits["max_slew_kpa_s"] = float(the_rig.default_max_slew_kpa_s)
        limits["max_slew_from"] = f"default_max_slew_kpa_s of the rig ({the_rig.source})"
        warnings.append(
            f"the recorded protocol sets no limits.max_slew_kpa_s: checking and ramping in at "
            f"the rig's default {limits['max_slew_kpa_s']:g} kPa/s ({the_rig.source})"
        )
    rec = _recorded(data)
    name = data.metadata.get("run", {}).get("protocol") or p.stem
    sched, facts = schedule_from_recorded(
        rec,
        rate_hz=data.rate_hz,
        speed=speed,
        start_s=start_s,
        end_s=end_s,
        loop=loop,
        max_pressure_kpa=limits["max_pressure_kpa"],
        max_slew_kpa_s=limits["max_slew_kpa_s"],
        name=f"replay of {name}",
    )
    sched.meta["limits"] = {
        "max_pressure_kpa": np.asarray(limits["max_pressure_kpa"], dtype=float).tolist(),
        "max_slew_kpa_s": limits["max_slew_kpa_s"],
        "max_slew_from": limits["max_slew_from"],
        "max_step_kpa": limits["max_step_kpa"],
    }
    peak = np.max(np.stack([np.maximum(s.start_kpa, s.end_kpa) for s in sched.segments]), axis=0)
    return {
        "source": str(p),
        "source_sha256": sha,
        "data": data,
        "log": log,
        "rig": the_rig,
        "schedule": sched,
        "facts": facts,
        "limits": limits,
        "recorded_time_scale": recorded_time_scale(data),
        "speed": speed,
        "skipped": skipped_summary(data),
        "peak_kpa": peak.tolist(),
        "warnings": warnings,
    }


def _channel_names(plan: dict[str, Any]) -> list[str]:
    n = plan["data"].n_channels
    names = str(plan["data"].metadata.get("run", {}).get("channels") or "").split(",")
    return names if len(names) == n and all(names) else [f"channel {c + 1}" for c in range(n)]


def _recorded_at(plan: dict[str, Any], k: int) -> int | None:
    """The recorded sample that replay sample ``k`` sends (None inside a ramp-in)."""
    f = plan["facts"]
    body = 0
    pos = 0
    for seg in plan["schedule"].segments:
        ramp = seg.tags.get("replay") == "ramp-in"
        if ramp:
            body = 0
        if k < pos + seg.n_samples:
            return None if ramp else int(f["first_sample"]) + body + (k - pos)
        pos += seg.n_samples
        if not ramp:
            body += seg.n_samples
    return None


def check_envelope(plan: dict[str, Any], backend: str, arm: Any) -> None:
    """Check everything the replay will send against the run's envelope (module
    armctl.replay.envelope): InputError naming the first offending sample. Adds the
    envelope, the protocol time scale and the peak slew to the plan."""
    tau = ev.protocol_time_scale(plan["recorded_time_scale"], plan["speed"])
    ev.check_time_scale(tau, backend, plan["recorded_time_scale"], plan["speed"], RATE_MIN)
    lo, hi = (np.asarray(x, dtype=float).reshape(-1) for x in arm.pressure_range_kpa())
    lim = plan["limits"]
    env = ev.Envelope(
        max_pressure_kpa=np.asarray(lim["max_pressure_kpa"], dtype=float),
        max_slew_kpa_s=float(lim["max_slew_kpa_s"]),
        slew_from=str(lim["max_slew_from"]),
        max_step_kpa=lim["max_step_kpa"],
        range_lo_kpa=lo,
        range_hi_kpa=hi,
        regulator_max_kpa=np.asarray(plan["rig"].max_kpa(), dtype=float),
    )
    sched = plan["schedule"]
    bad = ev.first_violation(sched, env, tau)
    if bad is not None:
        names = _channel_names(plan)
        r = _recorded_at(plan, bad.sample)
        rate = plan["facts"]["recorded_rate_hz"]
        where = (
            "a ramp-in the replay adds"
            if r is None
            else f"recorded sample {r}, {r / rate:.3f} s into the log"
        )
        raise InputError(
            f"replay sample {bad.sample} at {bad.t_s:.3f} s ({where}): {names[bad.channel]} "
            f"{bad.what}; nothing was sent",
            file=plan["source"],
        )
    plan["envelope"] = env
    plan["protocol_time_scale"] = tau
    plan["peak_slew_kpa_s"] = ev.peak_slew(
        sched, exempt_jumps=env.max_step_kpa is not None
    ).tolist()
    if tau < 1.0:
        plan["warnings"].append(
            f"the recorded motion runs at time scale {tau:g} ({1 / tau:.3g}x faster than its "
            "protocol): the fake rig only; slew is checked at protocol timing"
        )


def check_pacing(be: Any, plan: dict[str, Any]) -> None:
    """A paced backend (serial) must fit one exchange in the replay's sample period: checked
    here, before any file exists, as the runner would at its first sample."""
    if isinstance(be, Paced):
        be.set_sample_period(1.0 / float(plan["schedule"].rate_hz))


def plan_summary(plan: dict[str, Any]) -> dict[str, Any]:
    sched = plan["schedule"]
    f = plan["facts"]
    return {
        "ok": True,
        "dry_run": True,
        "source": plan["source"],
        "source_sha256": plan["source_sha256"],
        "protocol": sched.name,
        "rate_hz": sched.rate_hz,
        "speed": f["replay_rate_hz"] / f["recorded_rate_hz"],
        "n_samples": sched.max_samples,
        "duration_s": round(sched.max_duration_s, 6),
        "window_samples": [f["first_sample"], f["last_sample"]],
        "window_s": [
            f["first_sample"] / f["recorded_rate_hz"],
            (f["last_sample"] + 1) / f["recorded_rate_hz"],
        ],
        "loops": f["loops"],
        "segments": f["segments"],
        "gaps_filled": f["gaps_filled"],
        "ramp_in_samples": f["ramp_in_samples"],
        "peak_kpa": plan["peak_kpa"],
        "peak_slew_kpa_s": plan["peak_slew_kpa_s"],
        "recorded_time_scale": plan["recorded_time_scale"],
        "protocol_time_scale": plan["protocol_time_scale"],
        "limits": _limits_report(plan),
        "skipped": plan["skipped"],
        "warnings": list(plan["warnings"]),
    }


def _limits_report(plan: dict[str, Any]) -> dict[str, Any]:
    lim = plan["limits"]
    out = {
        "max_pressure_kpa": np.asarray(lim["max_pressure_kpa"], dtype=float).tolist(),
        "max_slew_kpa_s": lim["max_slew_kpa_s"],
        "max_slew_from": lim["max_slew_from"],
        "max_step_kpa": lim["max_step_kpa"],
        "from": lim["from"],
    }
    env = plan.get("envelope")
    if env is not None:
        out["calibrated_range_kpa"] = env.to_dict()["calibrated_range_kpa"]
        out["regulator_max_kpa"] = env.to_dict()["regulator_max_kpa"]
    return out


def timing_report(out: str | Path, plan: dict[str, Any]) -> dict[str, Any]:
    """Achieved sample times in the new log vs the schedule and vs the recording."""
    new, _ = load_run(out, want_state=False, want_markers=False, want_measured=False)
    sched = plan["schedule"]
    f = plan["facts"]
    period = 1e9 / sched.rate_hz
    s, t = new.command.sample, new.command.t_mono_ns.astype(np.float64)
    out_d: dict[str, Any] = {"samples_logged": int(len(s))}
    if len(s) < 2:
        return out_d
    err = (t - t[0]) - (s - s[0]) * period
    out_d["vs_schedule_ns"] = _stats(err)
    out_d["drift_vs_schedule_ns"] = _drift(s * period, err)
    # recorded: the first loop's body
    rec = plan["data"].command
    first, n_body = f["first_sample"], f["samples_per_loop"]
    seg0 = sched.segments[0]
    j0 = seg0.n_samples if seg0.tags.get("replay") == "ramp-in" else 0
    speed = f["replay_rate_hz"] / f["recorded_rate_hz"]
    rec_map = dict(zip(rec.sample.tolist(), rec.t_mono_ns.tolist(), strict=True))
    new_map = dict(zip(s.tolist(), new.command.t_mono_ns.tolist(), strict=True))
    pairs = [
        (rec_map[first + j], new_map[j0 + j])
        for j in range(n_body)
        if first + j in rec_map and j0 + j in new_map
    ]
    if len(pairs) > 1:
        a = np.array(pairs, dtype=np.float64)
        e = (a[:, 1] - a[0, 1]) - (a[:, 0] - a[0, 0]) / speed
        out_d["vs_recorded_ns"] = _stats(e)
        out_d["drift_vs_recorded_ns"] = _drift(a[:, 1], e)
        out_d["compared_samples"] = len(pairs)
    return out_d


def _stats(e: np.ndarray) -> dict[str, float]:
    """|error| percentiles around the constant offset (the median: a late first sample shifts
    every later one equally, which is not a timing error), and that offset."""
    off = float(np.median(e))
    a = np.abs(e - off)
    return {
        "p50": float(np.percentile(a, 50)),
        "p99": float(np.percentile(a, 99)),
        "max": float(a.max()),
        "offset": off,
    }


def _drift(t: np.ndarray, e: np.ndarray) -> float:
    """Drift over the replay (ns): the least-squares slope of the error times the span."""
    t = np.asarray(t, dtype=np.float64)
    span = float(t[-1] - t[0])
    if span <= 0 or len(t) < 2:
        return 0.0
    slope = np.polyfit(t - t[0], np.asarray(e, dtype=np.float64), 1)[0]
    return float(slope * span)


def replay_log(
    src: str | Path,
    *,
    backend: str = "fake",
    port: str | None = None,
    backend_opts: dict[str, str] | None = None,
    rig: str | Path | None = None,
    rate: float = 1.0,
    start_s: float | None = None,
    end_s: float | None = None,
    loop: int = 1,
    dry_run: bool = False,
    out: str | Path | None = None,
    arm: str | Path | None = None,
    tracker: str | None = None,
    true_arm: str | Path | None = None,
    predict: bool = True,
    time_source: Any = None,
    progress: Any = None,
    install_signals: bool = True,
    command_line: list[str] | None = None,
    force: bool = False,
    live: Any = None,
) -> dict[str, Any]:
    """Replay ``src`` (see the module doc). Returns the report (``armctl replay --json``).

    Every check that can refuse (options, the log, the envelope, the backend's pacing) runs
    before any file is created, in the dry run too: an InputError leaves no new file."""
    src = Path(src)
    if out is not None:
        check_output(out, "--out", force=force, suffix=".mcap")
    backend_class(backend)  # "unknown backend" before any rule about backends
    obs = make_tracker(default_tracker(tracker, backend), true_arm)  # options before the log
    plan = plan_replay(src, rate=rate, start_s=start_s, end_s=end_s, loop=loop, rig=rig)
    n_ch = plan["data"].n_channels
    the_arm = recorded_arm(plan["log"], arm)
    if int(the_arm.n_chambers) != n_ch:
        raise InputError(
            f"the log drives {n_ch} chambers but the arm has {the_arm.n_chambers}", field="--arm"
        )
    check_envelope(plan, backend, the_arm)
    out_path = Path(out) if out is not None else free_out_path(f"replay-{plan['schedule'].name}")
    check_output(out_path, "--out", force=force, suffix=".mcap")
    if out_path.resolve() == src.resolve():
        raise InputError("--out must not be the log being replayed", field="--out")
    # the fake rig's physics follows the replay: recorded sim speed x replay speed
    speed = (
        _recorded_fake_time_scale(plan["data"])
        * plan["facts"]["replay_rate_hz"]
        / plan["facts"]["recorded_rate_hz"]
    )
    opts = backend_options(backend, backend_opts, speed)
    be = create_backend(backend, rig=plan["rig"], port=port, options=opts, n_channels=n_ch)
    check_pacing(be, plan)
    if dry_run:
        return plan_summary(plan)
    f = plan["facts"]
    lim = plan["limits"]
    with RunSession(out_path, given=out is not None, force=force, backend=be,
                    observers=[o for o in (obs,) if o], live=live) as session:  # fmt: skip
        out_path = session.out
        replay_meta = {
            "source_path": str(src.resolve()),
            "source_sha256": plan["source_sha256"],
            "speed": f["replay_rate_hz"] / f["recorded_rate_hz"],
            "start_s": "" if start_s is None else start_s,
            "end_s": "" if end_s is None else end_s,
            "loops": f["loops"],
            "first_sample": f["first_sample"],
            "last_sample": f["last_sample"],
            "gaps_filled": f["gaps_filled"],
            "source_truncated": plan["data"].truncated,
            "limits_from": plan["limits"]["from"],
        }
        for a in plan["log"].attachments():
            if not a.name.startswith("arm/"):
                session.attach(a.name, a.data or b"", a.media_type)
        assert session.log is not None
        session.log.metadata("replay", replay_meta)
        run_meta = {
            "replay_of": str(src.resolve()),
            "replay_sha256": plan["source_sha256"],
            "replay_speed": replay_meta["speed"],
            # what a replay of this replay must know: the time scale it ran at, its limits
            "time_scale": plan["protocol_time_scale"],
            "max_slew_from": lim["max_slew_from"],
            "command_line": " ".join(command_line or []),
            "compile_warnings": list(plan["warnings"]),
        }
        result = session.run(
            plan["schedule"],
            arm=the_arm,
            run_dir=out_path.parent,
            time_source=time_source,
            progress=progress,
            predict=predict,
            run_meta=run_meta,
            install_signals=install_signals,
        )
    rep = result.to_dict()
    rep.update(
        {
            "mode": "replay",
            "source": str(src),
            "source_sha256": plan["source_sha256"],
            "speed": replay_meta["speed"],
            "window_samples": [f["first_sample"], f["last_sample"]],
            "loops": f["loops"],
            "gaps_filled": f["gaps_filled"],
            "skipped": plan["skipped"],
            "limits": _limits_report(plan),
            "protocol_time_scale": plan["protocol_time_scale"],
            "peak_slew_kpa_s": plan["peak_slew_kpa_s"],
            "warnings": list(plan["warnings"]),
        }
    )
    try:
        rep["timing"] = timing_report(out_path, plan)
    except InputError as e:
        rep["timing"] = {"error": str(e)}
    return rep
