"""``armctl stereo board|calibrate|check`` and ``armctl track``: stereo vision (docs/vision.md)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import typer

from armctl.cli.common import JSON_HELP, console, emit, print_warnings
from armctl.cli.progress import CountBar, quiet_option, showing

FORCE_HELP = "Replace an existing output file."


def _parse_pose(text: str | None) -> Any:
    """'x,y,z,rx,ry,rz' (mm, rotation vector in degrees) -> 4x4, or None."""
    if text is None:
        return None
    import numpy as np  # lazy: start-up: loaded only when this command runs

    from armctl.cli.common import parse_floats  # lazy: start-up: loaded only when this command runs
    from armctl.vision.render import rotation

    v = parse_floats(text, "--board-in-arm", 6)
    T = np.eye(4)
    T[:3, :3] = rotation(*v[3:])
    T[:3, 3] = v[:3]
    return T


def register(app: typer.Typer) -> None:
    stereo = typer.Typer(
        help="Stereo calibration: print a board, calibrate the pair, check it (Table I).",
        short_help="Stereo calibration: board, calibrate, check.",
        no_args_is_help=True,
    )
    app.add_typer(stereo, name="stereo")

    @stereo.command("board", short_help="Draw a ChArUco board to print (PNG and YAML).")
    def board(
        out: Path = typer.Option(
            ..., "-o", "--out", help="Board image (.png); board.yaml beside it."
        ),
        squares: str = typer.Option("7x5", "--squares", help="COLUMNSxROWS (OpenCV's order)."),
        square_mm: float = typer.Option(30.0, "--square-mm", help="Square side, mm."),
        marker_mm: float = typer.Option(22.0, "--marker-mm", help="ArUco marker side, mm."),
        dictionary: str = typer.Option("DICT_5X5_100", "--dictionary", help="ArUco dictionary."),
        dpi: int = typer.Option(300, "--dpi", help="Print resolution."),
        force: bool = typer.Option(False, "--force", help=FORCE_HELP),
        as_json: bool = typer.Option(False, "--json", help=JSON_HELP),
    ) -> None:
        """Draw a ChArUco board to print, with its description (same name, .yaml).

        JSON: {"ok", "image", "board_file", "board": {...}, "size_mm", "image_px"}."""
        import cv2  # lazy: start-up: loaded only when this command runs
        from pydantic import ValidationError

        from armctl.errors import InputError  # lazy: start-up: loaded only when this command runs
        from armctl.outputs import check_output, write_output
        from armctl.vision.board import BoardSpec, board_yaml, parse_squares
        from armctl.vision.png_dpi import with_dpi

        check_output(out, "-o", force=force, suffix=".png")
        yml = check_output(out.with_suffix(".yaml"), "-o", force=force)
        cols, rows = parse_squares(squares)
        try:
            spec = BoardSpec(
                columns=cols, rows=rows, square_mm=square_mm, marker_mm=marker_mm,
                dictionary=dictionary, dpi=dpi,
            )  # fmt: skip
        except ValidationError as e:
            err = e.errors()[0]
            raise InputError(
                err["msg"], field="--" + str(err["loc"][0] if err["loc"] else "board")
            ) from None
        img = spec.image()
        ok, buf = cv2.imencode(".png", img)
        # OpenCV writes no pHYs chunk: without it a print "at 100 %" is not true to size
        write_output(out, with_dpi(buf.tobytes(), spec.dpi), force=force, flag="-o")
        write_output(yml, board_yaml(spec), force=force, flag="-o")
        res = {
            "ok": True,
            "image": str(out),
            "board_file": str(yml),
            "board": spec.model_dump(),
            "size_mm": list(spec.size_mm),
            "image_px": [int(img.shape[1]), int(img.shape[0])],
        }
        emit(
            res,
            as_json,
            lambda con: con.print(
                f"wrote {out} ({img.shape[1]}x{img.shape[0]} px at {spec.dpi} dpi: print at "
                f"100 % for {spec.square_mm:g} mm squares) and {yml}"
            ),
        )

    @stereo.command("calibrate", short_help="Calibrate the camera pair from board views.")
    def calibrate(
        sources: list[Path] = typer.Argument(..., help="CAM0_DIR CAM1_DIR, or one LOG.mcap."),
        board_file: Path = typer.Option(..., "--board", help="board.yaml of the printed board."),
        out: Path = typer.Option(..., "-o", "--out", help="stereo.yaml to write."),
        plot: Path = typer.Option(None, "--plot", help="Per-view residuals figure (.png)."),
        arm_view: str = typer.Option(
            None, "--arm-view", help="View (file stem or index) whose board defines the arm frame."
        ),
        board_in_arm: str = typer.Option(
            None,
            "--board-in-arm",
            help="Pose of that board in the arm base frame: x,y,z mm, rx,ry,rz rotation vector "
            "deg [default: the board frame is the arm frame].",
        ),
        min_views: int = typer.Option(4, "--min-views", help="Fewest usable view pairs."),
        names: str = typer.Option(
            None, "--names", help="Camera names NAME0,NAME1 [default: the log's, or left,right]."
        ),
        serials: str = typer.Option(
            None, "--serials", help="Camera serials S0,S1 [default: the log's, or none]."
        ),
        force: bool = typer.Option(False, "--force", help=FORCE_HELP),
        as_json: bool = typer.Option(False, "--json", help=JSON_HELP),
    ) -> None:
        """Calibrate the stereo pair from board views (intrinsics, distortion, pose of camera 1;
        joint refinement). Reports reprojection RMS in px per view and overall.

        JSON: {"ok", "out", "rms_px", "baseline_mm", "cameras", "views", "views_without_board",
        "views_in_one_camera", "n_views"}. Too few views: exit 2 with the count."""
        from armctl.errors import InputError  # lazy: start-up: loaded only when this command runs
        from armctl.outputs import PLOT_SUFFIXES, check_output, write_output
        from armctl.vision.board import load_board
        from armctl.vision.calibrate import calibrate_stereo, detect_views, register_arm
        from armctl.vision.sources import image_pairs
        from armctl.vision.stereo_file import stereo_yaml

        check_output(out, "-o", force=force, suffix=(".yaml", ".yml"))
        if plot is not None:
            check_output(plot, "--plot", force=force, suffix=PLOT_SUFFIXES)
        spec = load_board(board_file)
        pairs, cam_names, cam_serials = image_pairs(list(sources))
        cam_names = _pair(names, "--names") or cam_names
        cam_serials = _pair(serials, "--serials") or cam_serials
        views = detect_views(spec, pairs)
        sf, info = calibrate_stereo(
            spec, views, names=cam_names, serials=cam_serials, min_views=min_views
        )
        if arm_view is not None:
            match = [v for v in views if v.name == arm_view]
            if not match and arm_view.isdigit() and int(arm_view) < len(views):
                match = [views[int(arm_view)]]
            if not match:
                raise InputError(f"no view named {arm_view!r}", field="--arm-view")
            T = register_arm(sf, match[0], _parse_pose(board_in_arm))
            sf.arm_from_camera0 = [float(v) for v in T.ravel()]
        elif board_in_arm is not None:
            raise InputError("needs --arm-view", field="--board-in-arm")
        write_output(out, stereo_yaml(sf), force=force, flag="-o")
        if plot is not None:
            _plot_views(sf, plot, force)
        res = {
            "ok": True,
            "out": str(out),
            "rms_px": sf.rms_px,
            "baseline_mm": sf.baseline_mm,
            "cameras": [c.model_dump() for c in sf.cameras],
            "views": [v.model_dump() for v in sf.views],
            "views_without_board": sf.views_without_board,
            "views_in_one_camera": [
                n for n in info["missing_in_one"] if n not in sf.views_without_board
            ],
            "n_views": len(views),
            "registered": arm_view is not None,
        }

        def human(con: Any) -> None:
            for v in sf.views:
                con.print(f"  view {v.view}: RMS {v.rms_px} px, corners {v.corners}")
            if sf.views_without_board:
                con.print(f"  no board found in: {', '.join(sf.views_without_board)}")
            con.print(f"stereo RMS {sf.rms_px:.3f} px, baseline {sf.baseline_mm:.3f} mm -> {out}")

        emit(res, as_json, human)

    @stereo.command("check", short_help="Stereo-space error on held-out views (Table I).")
    def check(
        sources: list[Path] = typer.Argument(
            ..., help="CAM0_DIR CAM1_DIR (held-out views) or LOG.mcap."
        ),
        stereo_file: Path = typer.Option(..., "--stereo", help="stereo.yaml."),
        board_file: Path = typer.Option(
            None, "--board", help="board.yaml [default: the stereo file's]."
        ),
        as_json: bool = typer.Option(False, "--json", help=JSON_HELP),
    ) -> None:
        """Stereo-space error as in the paper's Table I: distances between triangulated board
        corners against the board's truth.

        Views the calibration was made from (the stereo file records their digests) are
        named in a warning: their error is the fit's, not a held-out one.

        JSON: {"ok", "mean_mm", "sd_mm", "max_mm", "min_mm", "n_pairs", "n_views",
        "views_without_board", "paper_table_i", "not_held_out", "warnings"}."""
        # lazy: start-up: loaded only when this command runs
        from armctl.vision.board import load_board
        from armctl.vision.calibrate import detect_views
        from armctl.vision.check import stereo_check
        from armctl.vision.sources import image_pairs
        from armctl.vision.stereo_file import load_stereo

        sf = load_stereo(stereo_file)
        if board_file is not None:
            sf.board = load_board(board_file)
        pairs, _, serials = image_pairs(list(sources))
        _check_size(sf, pairs, str(stereo_file))
        res = stereo_check(sf, detect_views(sf.board, pairs) if sf.board else [])
        if res["warnings"]:
            print_warnings(console(stderr=True), res["warnings"])

        def human(con: Any) -> None:
            from rich.table import Table  # lazy: start-up: loaded only when this command runs

            t = Table(
                title=f"stereo space error ({res['n_pairs']} corner pairs, {res['n_views']} views)"
            )
            for c in ("", "mean", "SD", "max", "min"):
                t.add_column(c, justify="right")
            keys = ("mean_mm", "sd_mm", "max_mm", "min_mm")
            t.add_row("armctl (mm)", *(f"{res[k]:.4f}" for k in keys))
            t.add_row("paper, ProAnalyst (mm)", *(f"{res['paper_table_i'][k]:.4f}" for k in keys))
            con.print(t)

        emit(res, as_json, human)

    @app.command("track", short_help="Measure the markers in a run's camera frames.")
    def track(
        log: Path = typer.Argument(..., help="Run log with camera frames."),
        stereo_file: Path = typer.Option(..., "--stereo", help="stereo.yaml of this camera pair."),
        out: Path = typer.Option(
            None, "-o", "--out", help="Output log [default: LOG-tracked.mcap]."
        ),
        markers: Path = typer.Option(
            None, "--markers", help="Marker file (size, colour; docs/vision.md)."
        ),
        force: bool = typer.Option(False, "--force", help=FORCE_HELP),
        quiet: bool = quiet_option(),
        as_json: bool = typer.Option(False, "--json", help=JSON_HELP),
    ) -> None:
        """Measure the markers in a run's frames: a NEW log with /markers/measured (base,
        segment ends, tip; residual px; not-seen markers as null), for analyze and calibrate.

        JSON: {"ok", "out", "pairs", "tracked", "incomplete_pairs", "missing_files", "missing",
        "seen", "not_seen", "residual_px_mean", ...}."""
        # lazy: start-up: loaded only when this command runs
        from armctl.vision.track import track_log

        dst = out if out is not None else log.with_name(log.stem + "-tracked.mcap")
        if showing(quiet):
            with CountBar(0, f"track {log.name}", "frame pairs") as bar:
                res = track_log(log, stereo_file, dst, marker_file=markers, force=force,
                                progress=bar)  # fmt: skip
        else:
            res = track_log(log, stereo_file, dst, marker_file=markers, force=force)

        def human(con: Any) -> None:
            con.print(
                f"{res['tracked']} of {res['pairs']} frame pairs tracked -> {dst}; seen: "
                + ", ".join(f"{k} {v}" for k, v in res["seen"].items())
            )
            if res["missing_files"]:
                first = ", ".join(res["missing"][:3])
                con.print(f"{res['missing_files']} frame files missing, skipped: {first} ...")

        emit(res, as_json, human)


def _pair(text: str | None, field: str) -> list[str] | None:
    from armctl.errors import InputError  # lazy: start-up: loaded only when this command runs

    if text is None:
        return None
    parts = [p.strip() for p in text.split(",")]
    if len(parts) != 2 or not all(parts):
        raise InputError(f"expected two comma-separated values, got {text!r}", field=field)
    return parts


def _check_size(sf: Any, pairs: list, where: str) -> None:
    from armctl.errors import InputError  # lazy: start-up: loaded only when this command runs

    if pairs:
        h, w = pairs[0][1][0].shape[:2]
        if [w, h] != list(sf.image_size):
            raise InputError(
                f"made for {sf.image_size[0]}x{sf.image_size[1]} images, these are {w}x{h}",
                file=where,
                field="image_size",
            )


def _plot_views(sf: Any, path: Path, force: bool) -> None:
    import matplotlib  # lazy: start-up: loaded only when this command runs

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # lazy: start-up: loaded only when this command runs
    import numpy as np

    names = [v.view for v in sf.views]
    x = np.arange(len(names))
    fig, ax = plt.subplots(figsize=(max(4, 0.4 * len(names) + 2), 3))
    for c in range(2):
        vals = [v.rms_px[c] if v.rms_px[c] is not None else np.nan for v in sf.views]
        ax.bar(x + (c - 0.5) * 0.4, vals, 0.4, label=sf.cameras[c].name)
    ax.set_xticks(x, names, rotation=90, fontsize=7)
    ax.set_ylabel("reprojection RMS (px)")
    ax.set_title(f"stereo calibration: overall {sf.rms_px:.3f} px")
    ax.legend()
    fig.tight_layout()
    from armctl.outputs import save_figure  # lazy: start-up: loaded only when this command runs

    save_figure(fig, path, force=force)
