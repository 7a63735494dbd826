"""``cowlift dmp DEMO.csv``: learn a DMP from a demonstration, roll it out, print the fit."""

from __future__ import annotations

import argparse
from pathlib import Path

#: ``cowlift dmp --n-basis`` range (the fit builds an n_basis × n_samples matrix).
N_BASIS_RANGE = (2, 1000)


def cmd_dmp(args: argparse.Namespace) -> int:
    import numpy as np

    # Deferred to the command: `cowlift --help` and the other commands do not load it.
    from cowlift_drake.dmp.demo import CRX25IA_JOINT_LIMITS_RAD, load_demo
    from cowlift_drake.dmp.primitive import Dmp
    from cowlift_drake.errors import DemoError, DmpError

    lo, hi = N_BASIS_RANGE
    if not lo <= args.n_basis <= hi:
        raise DmpError(f"--n-basis {args.n_basis}: expected an integer from {lo} to {hi}")
    if args.out is not None:  # checked before any work, so a bad path wastes nothing
        if args.out.is_dir():
            raise DmpError(f"--out {args.out}: is a directory, expected a .npz file to write")
        if not args.out.parent.is_dir():
            raise DmpError(f"--out {args.out}: folder {args.out.parent} does not exist")
    limits = None if args.no_joint_limits else CRX25IA_JOINT_LIMITS_RAD
    demo = load_demo(args.demo, joint_limits_rad=limits)
    if demo.n_samples < max(3, args.n_basis):
        raise DemoError(
            f"{args.demo}: the demo has {demo.n_samples} samples; --n-basis {args.n_basis} needs "
            f"at least {max(3, args.n_basis)}"
        )
    try:
        dmp = Dmp.fit(demo.t_s, demo.q, n_basis=args.n_basis, formulation=args.formulation,
                      joint_names=demo.joint_names, source=str(args.demo))
    except DmpError as exc:
        raise DmpError(f"{args.demo}: {exc}") from None
    roll = dmp.rollout(demo.t_s)
    rmse = float(np.sqrt(np.mean((roll.y - demo.q) ** 2)))
    print(f"demo: {args.demo} ({len(demo.t_s)} samples, {demo.q.shape[1]} joints, "
          f"{dmp.duration_s:.2f} s)")
    print(f"DMP: {args.n_basis} basis functions, formulation {args.formulation!r}")
    print(f"reproduction RMSE: {rmse:.2e} rad; final error "
          f"{float(np.max(np.abs(roll.y[-1] - demo.q[-1]))):.2e} rad")
    if args.out:
        dmp.save(args.out)
        print(f"saved: {args.out}")
    return 0


def add_dmp_parser(sub, handlers: dict) -> None:
    """Add ``dmp`` to ``sub``; ``handlers["dmp"]`` runs it."""
    p = sub.add_parser("dmp", help="learn a DMP from a demonstration CSV and report the fit")
    p.add_argument("demo", type=Path, help="demonstration CSV (t_s, <joint>_rad, ...)")
    p.add_argument("--n-basis", type=int, default=50,
                   help=f"number of basis functions, {N_BASIS_RANGE[0]}..{N_BASIS_RANGE[1]} (50)")
    p.add_argument("--formulation", choices=("robust", "paper"), default="robust",
                   help="forcing-term formulation (robust)")
    p.add_argument("--out", type=Path, help="save the learned DMP here (.npz)")
    p.add_argument("--no-joint-limits", action="store_true",
                   help="a demo of another robot: skip the CRX-25iA joint-range check (values "
                        "beyond two turns are still refused)")
    handlers["dmp"] = cmd_dmp
