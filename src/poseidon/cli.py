"""The ``poseidon`` command: check dives, make synthetic dives, rebuild the CAD models."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def _validate(args: argparse.Namespace) -> int:
    from poseidon.inputs.dive import DiveError, load_dive

    status = 0
    for root in args.dives:
        try:
            dive = load_dive(root, args.registry)
        except DiveError as exc:
            print(f"{root}: cannot be read\n{exc}", file=sys.stderr)
            status = 1
            continue
        print(f"{dive.name} ({root}): {len(dive.objects)} object(s) ready")
        for oid, why in dive.skipped.items():
            print(f"  skipped {oid}: {why}")
            status = 1
    return status


def _synth(args: argparse.Namespace) -> int:
    from poseidon.synth import generate_dive

    models = args.models.split(",") if args.models else None
    out = generate_dive(
        Path(args.out),
        seed=args.seed,
        n_objects=args.objects,
        difficulty=args.difficulty,
        n_frames=args.frames,
        width=args.width,
        height=args.height,
        models=models,
        name=args.name,
        lens=args.lens,
    )
    print(out)
    return 0


def _make_cad(args: argparse.Namespace) -> int:
    from poseidon.inputs.cadgen import write_registry

    write_registry(Path(args.out))
    return 0


def _fetch_models(args: argparse.Namespace) -> int:
    import yaml

    from poseidon.core.config import deep_merge
    from poseidon.inputs.models import KINDS, configured_models, fetch

    config: dict = {}
    for path in args.configfile:
        config = deep_merge(config, yaml.safe_load(Path(path).read_text()) or {})
    wanted = configured_models(config, args.models_dir)
    for spec in args.model:
        kind, _, model = spec.partition("=")
        if kind not in KINDS or not model:
            kinds = ", ".join(KINDS)
            print(f"--model {spec}: expected KIND=ID, KIND one of {kinds}", file=sys.stderr)
            return 2
        wanted.append((kind, model, args.models_dir or "models"))
    if not wanted:
        print("no models named in the config or with --model; nothing to fetch", file=sys.stderr)
        return 1
    for kind, model, folder in wanted:
        print(f"{kind} {model}: {fetch(kind, model, folder, force=args.force)}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="poseidon", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("validate", help="check dive folders against the dive format")
    p.add_argument("dives", nargs="+", help="dive folders (each with dive.yaml, objects.csv)")
    p.add_argument("--registry", default=None, help="CAD registry (default: resources/cad)")
    p.set_defaults(func=_validate)

    p = sub.add_parser("synth", help="render a synthetic survey dive with ground truth")
    p.add_argument("--out", required=True, help="dive folder to write")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--objects", type=int, default=3)
    p.add_argument("--difficulty", choices=["easy", "normal", "hard"], default="normal")
    p.add_argument("--frames", type=int, default=None, help="frames per clip (default 30-60)")
    p.add_argument("--width", type=int, default=1280)
    p.add_argument("--height", type=int, default=720)
    p.add_argument("--models", default=None, help="comma-separated CAD model names")
    p.add_argument("--name", default=None, help="dive name (default from the seed)")
    p.add_argument(
        "--lens",
        choices=["rov", "wide", "pinhole"],
        default="rov",
        help="rov: wide-angle, distorted (default); wide: no distortion; pinhole: 0.6-1.1 x width",
    )
    p.set_defaults(func=_synth)

    p = sub.add_parser("make-cad", help="rebuild the CAD models and models.yaml")
    p.add_argument("--out", default="resources/cad")
    p.set_defaults(func=_make_cad)

    p = sub.add_parser(
        "fetch-models",
        help="download the foundation models a config names (on a machine with internet)",
    )
    p.add_argument(
        "--configfile",
        nargs="+",
        default=["config/config.yaml"],
        help="workflow config(s), later ones merged over earlier (default: config/config.yaml)",
    )
    p.add_argument("--models-dir", default=None, help="folder to fill (default: the config's)")
    p.add_argument(
        "--model",
        action="append",
        default=[],
        help="also fetch KIND=ID, e.g. sam=facebook/sam-vit-huge",
    )
    p.add_argument("--force", action="store_true", help="fetch again models already there")
    p.set_defaults(func=_fetch_models)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
