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

Limits: commands are checked against the recorded ``max_pressure_kpa`` and the rig's
regulator range before anything moves; like ``armctl run --time-scale``, ``--rate`` speeds
the recorded motion up without re-checking slew at the faster speed (limits are checked at
the recorded timing, where the original run passed). When ``--start`` begins at a non-zero
command and the protocol had ``limits.max_slew_kpa_s``, a ramp-in from 0 kPa at that slew
rate is added (and between loops, from the last command back to the first).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from armctl.errors import InputError

RATE_MIN, RATE_MAX = 0.1, 10.0


def _protocol_limits(log: Any) -> dict[str, Any]:
    """``limits`` of the protocol attached to the log (best effort, {} if none)."""
    import yaml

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


def recorded_limits(data: Any, log: Any) -> tuple[np.ndarray, float | None, str]:
    """(max_pressure_kpa per channel, max_slew_kpa_s or None, where they came from)."""
    run = data.metadata.get("run", {})
    lim = _protocol_limits(log)
    slew = lim.get("max_slew_kpa_s")
    slew = float(slew) if isinstance(slew, (int, float)) and slew > 0 else None
    raw = run.get("max_pressure_kpa")
    if raw:
        try:
            vals = json.loads(raw)
            arr = np.broadcast_to(np.asarray(vals, dtype=float), (data.n_channels,)).copy()
            if np.isfinite(arr).all():
                return arr, slew, "log metadata run.max_pressure_kpa"
        except (ValueError, TypeError):
            pass
    mp = lim.get("max_pressure_kpa")
    if isinstance(mp, (int, float)):
        return np.full(data.n_channels, float(mp)), slew, "attached protocol limits"
    raise InputError(
        "the log records no pressure limit (no run.max_pressure_kpa metadata and no attached "
        "protocol limits): refusing to replay without the recorded interlock",
        file=data.path,
    )


def _recorded(data: Any) -> Any:
    from armctl.replay.schedule import Recorded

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


def _arm_for(data: Any, log: Any, arm_path: str | Path | None) -> Any:
    from armctl.model import load_arm
    from armctl.replay.predict_only import arm_from_text

    if arm_path is not None:
        return load_arm(arm_path)
    for a in log.attachments():
        if a.name.startswith("arm/"):
            try:
                return arm_from_text(a.text(), f"{data.path}:{a.name}")
            except InputError:
                break
    return load_arm(None)


def _recorded_fake_time_scale(data: Any) -> float:
    """The source run's fake-rig ``time_scale`` option (1 if it used none or other hardware)."""
    run = data.metadata.get("run", {})
    try:
        desc = json.loads(run.get("backend_description") or "{}")
        ts = float((desc.get("options") or {}).get("time_scale", 1.0))
    except (ValueError, TypeError, AttributeError):
        return 1.0
    return ts if np.isfinite(ts) and ts > 0 and desc.get("backend") == "fake" else 1.0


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
) -> dict[str, Any]:
    """Read the log and build the replay schedule; checks limits. Touches no hardware."""
    from armctl.analysis.logdata import load_run, sha256_of, skipped_summary
    from armctl.replay.schedule import schedule_from_recorded

    speed = check_rate(rate)
    if loop < 1:
        raise InputError(f"must be >= 1, got {loop}", field="--loop")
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
    sha = sha256_of(p)
    max_kpa, slew, limits_from = recorded_limits(data, log)
    rec = _recorded(data)
    name = data.metadata.get("run", {}).get("protocol") or p.stem
    sched, facts = schedule_from_recorded(
        rec,
        rate_hz=data.rate_hz,
        speed=speed,
        start_s=start_s,
        end_s=end_s,
        loop=loop,
        max_pressure_kpa=max_kpa,
        max_slew_kpa_s=slew,
        name=f"replay of {name}",
    )
    peak = np.max(np.stack([np.maximum(s.start_kpa, s.end_kpa) for s in sched.segments]), axis=0)
    over = np.flatnonzero(peak > max_kpa + 1e-9)
    if over.size:
        c = int(over[0])
        raise InputError(
            f"recorded command {peak[c]:g} kPa on channel {c + 1} is above the "
            f"recorded limit {max_kpa[c]:g} kPa",
            file=str(p),
        )
    skipped = skipped_summary(data)
    return {
        "source": str(p),
        "source_sha256": sha,
        "data": data,
        "log": log,
        "schedule": sched,
        "facts": facts,
        "limits": {
            "max_pressure_kpa": max_kpa.tolist(),
            "max_slew_kpa_s": slew,
            "from": limits_from,
        },
        "skipped": skipped,
        "peak_kpa": peak.tolist(),
    }


def check_rig(plan: dict[str, Any], rig: Any) -> None:
    """Every replayed command must lie inside the regulators' range."""
    reg = rig.max_kpa
    reg = np.asarray(reg() if callable(reg) else reg, dtype=float)
    peak = np.asarray(plan["peak_kpa"])
    over = np.flatnonzero(peak > reg + 1e-9)
    if over.size:
        c = int(over[0])
        raise InputError(
            f"recorded command {peak[c]:g} kPa on channel {c + 1} is above "
            f"the regulator's range {reg[c]:g} kPa",
            field="--rig",
        )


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
        "limits": plan["limits"],
        "skipped": plan["skipped"],
    }


def timing_report(out: str | Path, plan: dict[str, Any]) -> dict[str, Any]:
    """Achieved sample times in the new log vs the schedule and vs the recording."""
    from armctl.analysis.logdata import load_run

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
) -> dict[str, Any]:
    """Replay ``src`` (see the module doc). Returns the report (``armctl replay --json``)."""
    from armctl.hal.registry import backend_class, create_backend
    from armctl.hal.rig import load_rig
    from armctl.outputs import check_output
    from armctl.runner.execute import open_log_writer
    from armctl.runner.setup import backend_options, default_tracker, free_out_path
    from armctl.trackers import make_tracker

    src = Path(src)
    if out is not None:
        check_output(out, "--out", force=force, suffix=".mcap")
    plan = plan_replay(src, rate=rate, start_s=start_s, end_s=end_s, loop=loop)
    n_ch = plan["data"].n_channels
    the_rig = load_rig(rig, n_channels=n_ch)
    check_rig(plan, the_rig)
    # every option is checked before the dry run returns, as the replay itself would
    backend_class(backend)
    the_arm = _arm_for(plan["data"], plan["log"], arm)
    if int(the_arm.n_chambers) != n_ch:
        raise InputError(
            f"the log drives {n_ch} chambers but the arm has {the_arm.n_chambers}", field="--arm"
        )
    obs = make_tracker(default_tracker(tracker, backend), true_arm)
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
    be = create_backend(backend, rig=the_rig, port=port, options=opts, n_channels=n_ch)
    if dry_run:
        return plan_summary(plan)
    from armctl.runner.engine import run_schedule

    w, out_path = open_log_writer(out_path, out is not None, force)
    f = plan["facts"]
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
    try:
        for a in plan["log"].attachments():
            if not a.name.startswith("arm/"):
                w.attach(a.name, a.data or b"", a.media_type, a.log_time_ns)
        w.metadata("replay", replay_meta)
    except BaseException:
        w.close({"exit_code": "1", "reason": "replay setup failed"})
        be.close()
        raise
    run_meta = {
        "replay_of": str(src.resolve()),
        "replay_sha256": plan["source_sha256"],
        "replay_speed": replay_meta["speed"],
        "command_line": " ".join(command_line or []),
    }
    result = run_schedule(
        plan["schedule"],
        be,
        arm=the_arm,
        log=w,
        observers=[o for o in (obs,) if o],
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
            "limits": plan["limits"],
        }
    )
    try:
        rep["timing"] = timing_report(out_path, plan)
    except InputError as e:
        rep["timing"] = {"error": str(e)}
    return rep
