"""``python -m dualadapt.bench``: the benchmarks without the command line's other commands (the
same figures as ``dualadapt bench``)."""

from __future__ import annotations

from pathlib import Path

from .compare import check_checkout, compare_checkouts, format_comparison
from .report import check_json_path, format_report, write_json
from .run import run_benchmarks


def main(argv=None) -> int:
    import argparse

    ap = argparse.ArgumentParser(prog="python -m dualadapt.bench",
                                 description="Benchmarks: the paper's closed loop against baselines measured in the "
                                             "same run.")
    ap.add_argument("--repeat", type=int, default=7, help="timed runs per controller (default 7)")
    ap.add_argument("--json", type=Path, help="also write the figures as JSON to this file")
    ap.add_argument("--no-cold", action="store_true", help="skip the fresh-process measurements")
    ap.add_argument("--montecarlo", type=int, default=200,
                    help="Monte-Carlo samples timed on 1 and 2 workers (0: skip)")
    ap.add_argument("--baseline", type=Path, help="also compare with this checkout of another commit (a git worktree)")
    ap.add_argument("--rounds", type=int, default=3,
                    help="alternated fresh processes per side with --baseline (default 3)")
    ap.add_argument("--ab-montecarlo", type=int, default=1000,
                    help="with --baseline, also the whole montecarlo command of N samples on each side (0: skip)")
    args = ap.parse_args(argv)
    if args.repeat < 1:
        ap.error(f"--repeat must be at least 1, got {args.repeat}")
    if args.montecarlo < 0:
        ap.error(f"--montecarlo must be 0 (skip) or a number of samples, got {args.montecarlo}")
    if args.rounds < 1:
        ap.error(f"--rounds must be at least 1, got {args.rounds}")
    try:
        if args.json is not None:
            check_json_path(args.json)
        if args.baseline is not None:
            check_checkout(args.baseline)
    except ValueError as err:
        ap.error(str(err))
    data = run_benchmarks(repeat=args.repeat, cold=not args.no_cold, mc_samples=args.montecarlo)
    print(format_report(data), flush=True)  # first: a failed write below does not lose the figures
    if args.baseline is not None:
        data["comparison"] = compare_checkouts(args.baseline, rounds=args.rounds, repeat=args.repeat,
                                               cold=not args.no_cold, montecarlo=max(0, args.ab_montecarlo))
        print("\n" + format_comparison(data["comparison"]), flush=True)
    if args.json is not None:
        print(f"wrote {write_json(data, args.json)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
