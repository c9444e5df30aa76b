"""`cdam-analyze BAG [BAG ...]`: rosbags → Table-2 style tracking figures and plots.

For each bag: e = q_r − q at every controller tick (q_r from `reference_sample`, q from the
`joint_states` message with the same stamp, joints matched by name), RMSE and MAE (maximum
absolute error) per joint in degrees, optionally within [--start, --end] seconds from the first
tick; control-effort smoothness from `torque_command` at the same stamps: total variation of the
torque per second, the share of its (mean-removed) power above --cutoff-hz, and the share of
ticks at the torque limit. With several bags, the reductions of --reference against each other
bag, as the paper's text states them.

Bags are opened read-only (rosbags, no ROS needed): ours, `cdam-sim`'s, and `ros2 bag record`'s
(MCAP or sqlite3).
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from cdam_control.bag import decode
from cdam_control.cli import run_main
from cdam_control.metrics import reduction, total_variation_rate, tracking_metrics

FloatArray = NDArray[np.float64]
FORMATS = ("text", "markdown", "csv", "json")


class AnalysisError(Exception):
    """A bag that cannot be analysed; the message names the bag and the problem."""


@dataclass
class BagSeries:
    """One recorded run as the analysis reads it: the tick stamps, reference, measured angle and
    torque per joint, and the figures `analyse` adds."""

    path: Path
    joints: list[str]
    t_ns: NDArray[np.int64]  # tick stamps
    q_r: FloatArray  # (n, J)
    q: FloatArray  # (n, J)
    u: FloatArray | None  # (n, J) or None when the bag has no torque_command
    non_finite: int = 0  # ticks left out: a non-finite measured or reference position
    figures: dict[str, Any] = field(default_factory=dict)

    @property
    def name(self) -> str:
        """The bag's directory name, which names its row."""
        return self.path.name


def _topic(conns: dict[str, Any], name: str) -> Any:
    return conns.get("/" + name) or conns.get(name)


def _warn(text: str) -> None:
    print(f"warning: {text}", file=sys.stderr)


def load_bag(path: str | Path) -> BagSeries:
    """Read a rosbag2 directory's reference, joint angles and torque into a BagSeries;
    AnalysisError saying what is missing or malformed."""
    from cdam_control.bag import NotABagError, open_bag

    p = Path(path)
    if not p.exists():
        raise AnalysisError(f"{p}: no such file or directory")
    if not p.is_dir():
        raise AnalysisError(f"{p}: not a rosbag2 directory (give the directory that holds metadata.yaml)")
    try:
        with open_bag(p, _warn) as reader:
            conns = {c.topic: c for c in reader.connections}
            js, ref, tq = (
                _topic(conns, "joint_states"),
                _topic(conns, "reference_sample"),
                _topic(conns, "torque_command"),
            )
            for name, c in (("joint_states", js), ("reference_sample", ref)):
                if c is None:
                    raise AnalysisError(f"{p}: no '{name}' topic (has: {', '.join(sorted(conns)) or 'none'})")
            wanted = [c for c in (js, ref, tq) if c is not None]
            states: dict[int, tuple[list[str], Any]] = {}
            refs: list[tuple[int, list[str], Any]] = []
            torques: dict[int, tuple[list[str], Any]] = {}
            raws: dict[int, list[bytes]] = {c.id: [] for c in wanted}
            for conn, _, raw in reader.messages(connections=wanted):
                raws[conn.id].append(bytes(raw))
            for conn in wanted:
                is_ref = conn.id == ref.id
                batch = decode(reader, conn.msgtype, raws[conn.id], reference=is_ref)
                if is_ref:
                    refs = [(st, names, arr[0]) for st, names, arr in batch]
                else:
                    is_js = conn.id == js.id
                    target = states if is_js else torques
                    target.update({st: (n, arr[0 if is_js else 2]) for st, n, arr in batch})
    except AnalysisError:
        raise
    except NotABagError as exc:
        raise AnalysisError(str(exc)) from None
    except Exception as exc:  # rosbags raises several types for damaged files
        raise AnalysisError(f"{p}: unreadable or truncated bag ({type(exc).__name__}: {exc})") from None
    if not refs:
        raise AnalysisError(f"{p}: 'reference_sample' holds no samples")
    joints = refs[0][1]
    rows_t, rows_r, rows_q, rows_u = [], [], [], []
    non_finite = 0
    for stamp, names, qr in refs:
        st = states.get(stamp)
        if st is None:
            continue
        sn, pos = st
        try:
            q = [pos[sn.index(j)] for j in joints]
            r = [qr[names.index(j)] for j in joints]
        except (ValueError, IndexError):
            continue
        if not all(math.isfinite(v) for v in (*q, *r)):
            non_finite += 1  # the controller refused such a state too; it is no tracking error
            continue
        rows_t.append(stamp)
        rows_r.append(r)
        rows_q.append(q)
        tu = torques.get(stamp)
        if tu is not None:
            try:
                rows_u.append([tu[1][tu[0].index(j)] for j in joints])
            except (ValueError, IndexError):
                rows_u.append([math.nan] * len(joints))
        else:
            rows_u.append([math.nan] * len(joints))
    if not rows_t:
        raise AnalysisError(f"{p}: no 'reference_sample' stamp matches a 'joint_states' stamp: nothing to compare")
    u = np.array(rows_u, dtype=float)
    return BagSeries(
        p,
        joints,
        np.array(rows_t, dtype=np.int64),
        np.array(rows_r, dtype=float),
        np.array(rows_q, dtype=float),
        None if np.all(np.isnan(u)) else u,
        non_finite,
    )


def analyse(
    bag: BagSeries, start: float | None, end: float | None, cutoff_hz: float, torque_limit: float
) -> dict[str, Any]:
    """The tracking figures of `bag` between `start` and `end` [s from the first tick]: RMSE, MAE,
    torque variation and the share of torque above `cutoff_hz` per joint, and the saturated share
    against `torque_limit`."""
    t = (bag.t_ns - bag.t_ns[0]) * 1e-9
    keep = np.ones(t.size, dtype=bool)
    if start is not None:
        keep &= t >= start
    if end is not None:
        keep &= t <= end
    if not keep.any():
        raise AnalysisError(f"{bag.path}: no ticks between --start and --end (the run lasts {t[-1]:.3f} s)")
    m = tracking_metrics(bag.q_r[keep], bag.q[keep])
    out: dict[str, Any] = {
        "path": str(bag.path),
        "name": bag.name,
        "joints": bag.joints,
        "ticks": int(keep.sum()),
        "duration_s": float(t[keep][-1] - t[keep][0]),
        "rmse_deg": list(m.rmse_deg),
        "mae_deg": list(m.mae_deg),
        "non_finite_ticks": bag.non_finite,
    }
    if bag.u is not None:
        u = bag.u[keep]
        dt = float(np.median(np.diff(t[keep]))) if keep.sum() > 1 else 1e-3
        # A tick whose torque_command the bag lacks (a recorder drops one now and then) is left
        # out of the torque's figures, not made a NaN of them: TV over the pairs of ticks that
        # both have one, the spectrum and saturation over the ticks that have one.
        have = np.all(np.isfinite(u), axis=1)
        out["ticks_without_torque"] = int((~have).sum())
        if have.all():
            tv = total_variation_rate(u, dt)
        else:
            pairs = have[1:] & have[:-1]
            tv = np.abs(np.diff(u, axis=0))[pairs].sum(axis=0) / (dt * max(int(pairs.sum()), 1))
            u = u[have]
        out["torque_tv_per_s"] = [float(v) for v in tv]
        out["torque_power_above_cutoff"] = [float(v) for v in high_frequency_share(u, dt, cutoff_hz)]
        out["saturation_share"] = [float(v) for v in np.mean(np.abs(u) >= torque_limit * (1 - 1e-9), axis=0)]
    bag.figures = out
    return out


def high_frequency_share(u: FloatArray, dt: float, cutoff_hz: float) -> FloatArray:
    """Share of the mean-removed torque's power above `cutoff_hz`, per joint."""
    x = u - u.mean(axis=0)
    spec = np.abs(np.fft.rfft(x, axis=0)) ** 2
    f = np.fft.rfftfreq(x.shape[0], dt)
    total = spec.sum(axis=0)
    return np.where(total > 0, spec[f > cutoff_hz].sum(axis=0) / np.where(total > 0, total, 1.0), 0.0)


def reduction_lines(figs: list[dict[str, Any]], reference: str) -> list[str]:
    """One line per bag: how much its RMSE and MAE decrease (or increase) against bag `reference`,
    the paper's percentages."""
    ref = next(f for f in figs if f["name"] == reference)
    lines = []
    for f in figs:
        if f is ref:
            continue
        parts = []
        for metric, key in (("RMSE", "rmse_deg"), ("MAE", "mae_deg")):
            for j in range(len(ref[key])):
                r = reduction(ref[key][j], f[key][j])
                verb = "decreases" if r >= 0 else "increases"
                parts.append(f"{metric} of joint {j + 1} {verb} {abs(r):.1f}%")
        lines.append(f"{ref['name']} vs {f['name']}: " + ", ".join(parts))
    return lines


def render(figs: list[dict[str, Any]], fmt: str, reference: str | None) -> str:
    """The table of `figs` as text, markdown, csv or json (`fmt`), with the reduction lines against
    `reference` when given."""
    head = [
        "bag",
        "RMSE e1",
        "RMSE e2",
        "MAE e1",
        "MAE e2",
        "TV u1 /s",
        "TV u2 /s",
        "HF u1",
        "HF u2",
        "sat u1",
        "sat u2",
    ]

    def row(f: dict[str, Any]) -> list[str]:
        extra = []
        for k in ("torque_tv_per_s", "torque_power_above_cutoff", "saturation_share"):
            extra += [f"{v:.4g}" for v in f[k]] if k in f else ["-", "-"]
        return [f["name"], *(f"{v:.4f}" for v in (*f["rmse_deg"], *f["mae_deg"])), *extra]

    reductions = reduction_lines(figs, reference) if reference and len(figs) > 1 else []
    if fmt == "json":
        # strict JSON: a figure that cannot be computed (a torque that is NaN throughout) is null
        doc = _finite_or_null({"bags": figs, "reference": reference, "reductions": reductions})
        return json.dumps(doc, indent=2, allow_nan=False)
    if fmt == "csv":
        buf = io.StringIO()
        w = csv.writer(buf)
        w.writerow(head)
        for f in figs:
            w.writerow(row(f))
        return buf.getvalue().rstrip("\n")
    rows = [row(f) for f in figs]
    if fmt == "markdown":
        lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        lines += ["| " + " | ".join(r) + " |" for r in rows]
    else:
        widths = [max(len(head[i]), *(len(r[i]) for r in rows)) for i in range(len(head))]
        lines = ["  ".join(h.rjust(w) if i else h.ljust(w) for i, (h, w) in enumerate(zip(head, widths, strict=True)))]
        lines.append("-" * len(lines[0]))
        lines += [
            "  ".join(c.rjust(w) if i else c.ljust(w) for i, (c, w) in enumerate(zip(r, widths, strict=True)))
            for r in rows
        ]
    if reductions:
        lines += ["", *reductions]
    return "\n".join(lines)


def _finite_or_null(x: Any) -> Any:
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if isinstance(x, dict):
        return {k: _finite_or_null(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_finite_or_null(v) for v in x]
    return x


def build_parser() -> argparse.ArgumentParser:
    """cdam-analyze's argument parser."""
    ap = argparse.ArgumentParser(prog="cdam-analyze", description=__doc__.split("\n\n")[0])
    ap.add_argument("bags", nargs="+", metavar="BAG", help="rosbag2 directories")
    ap.add_argument("--start", type=float, default=None, help="seconds from the first tick (default: the start)")
    ap.add_argument("--end", type=float, default=None, help="seconds from the first tick (default: the end)")
    ap.add_argument("--format", choices=FORMATS, default="text")
    ap.add_argument(
        "--reference",
        default=None,
        help="bag name (directory name) to compare the others with (default: the first bag)",
    )
    ap.add_argument("--cutoff-hz", type=float, default=50.0, help="for the torque power share (default %(default)s)")
    ap.add_argument(
        "--torque-limit", type=float, default=1.8, help="for the saturation share [N m] (default %(default)s)"
    )
    ap.add_argument("--plot", metavar="DIR", default=None, help="write comparison.png (tracking, errors, torques)")
    return ap


def run_cli(argv: list[str] | None = None) -> int:
    """cdam-analyze on `argv`: read the bags, print or write the table and plots; returns the exit
    code."""
    args = build_parser().parse_args(argv)
    for name in ("start", "end", "cutoff_hz", "torque_limit"):
        v = getattr(args, name)
        if v is not None and not math.isfinite(v):
            raise AnalysisError(f"--{name.replace('_', '-')}: must be a finite number, got {v}")
    if args.start is not None and args.end is not None and args.end <= args.start:
        raise AnalysisError(f"--end ({args.end}) must be after --start ({args.start})")
    if not args.cutoff_hz > 0:
        raise AnalysisError(f"--cutoff-hz: a positive frequency, got {args.cutoff_hz}")
    if not args.torque_limit > 0:
        raise AnalysisError(f"--torque-limit: a positive torque [N m], got {args.torque_limit}")
    seen: dict[Path, str] = {}
    for b in args.bags:
        key = Path(b).resolve()
        if key in seen:
            raise AnalysisError(f"{b}: given twice (also as {seen[key]}); each bag is compared once")
        seen[key] = b
    if args.plot and Path(args.plot).exists() and not Path(args.plot).is_dir():
        raise AnalysisError(f"--plot: {args.plot} is not a directory")
    bags = [load_bag(b) for b in args.bags]
    names = [b.name for b in bags]
    reference = args.reference or names[0]
    if reference not in names:
        raise AnalysisError(f"--reference: no bag named '{reference}'; bags: {', '.join(names)}")
    figs = [analyse(b, args.start, args.end, args.cutoff_hz, args.torque_limit) for b in bags]
    for b, f in zip(bags, figs, strict=True):
        if b.non_finite:
            print(
                f"cdam-analyze: {b.name}: {b.non_finite} tick(s) with a non-finite position left out", file=sys.stderr
            )
        if f.get("ticks_without_torque"):
            print(
                f"cdam-analyze: {b.name}: {f['ticks_without_torque']} tick(s) without a torque_command in the bag: "
                "the torque's figures are over the others",
                file=sys.stderr,
            )
    print(render(figs, args.format, reference if len(bags) > 1 else None))
    if args.plot:
        from cdam_control.plots import Series, plot_comparison

        out = Path(args.plot)
        try:
            out.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise AnalysisError(f"--plot: cannot create {out} ({exc.strerror or exc})") from None
        series = [
            Series(b.name, (b.t_ns - b.t_ns[0]) * 1e-9, b.q_r, b.q, b.u if b.u is not None else np.zeros_like(b.q))
            for b in bags
        ]
        limit = (args.torque_limit, args.torque_limit)
        plot_comparison(series, "tracking, errors, control efforts", out / "comparison.png", limit)
        print(f"\nwrote {out / 'comparison.png'}", file=sys.stderr)
    return 0


def main(argv: list[str] | None = None) -> int:
    """The `cdam-analyze` entry point: a refused input ends in one line and exit code 2."""
    return run_main("cdam-analyze", run_cli, argv, (AnalysisError,))


if __name__ == "__main__":
    sys.exit(main())
