"""``rigconsole serve`` and ``rigconsole bench NAME``."""

from __future__ import annotations

import argparse
import json
import logging
import sys
from collections.abc import Sequence
from pathlib import Path

from rigconsole.config import ConfigError


def _serve(args: argparse.Namespace) -> int:
    import uvicorn
    from pydantic import ValidationError

    from rigconsole.app import create_app
    from rigconsole.settings import Settings

    overrides: dict[str, object] = {}
    if args.config:
        overrides["config_file"] = Path(args.config)
    if args.host:
        overrides["host"] = args.host
    if args.port is not None:
        overrides["port"] = args.port
    try:
        settings = Settings(**overrides)  # type: ignore[arg-type]
        settings, generated = settings.with_generated_tokens()
        app = create_app(settings)
    except (ConfigError, ValidationError, ValueError) as exc:
        print(f"rigconsole: refused to start: {exc}", file=sys.stderr)
        return 2
    base = f"http://{settings.host}:{settings.port}"
    note = "generated for this run" if generated else "from the environment"
    print(f"rigconsole {base}  (tokens {note})", flush=True)
    for line in page_urls(base, settings.operator_token, settings.supervisor_token, settings.viz):
        print(line, flush=True)
    uvicorn.run(app, host=settings.host, port=settings.port, log_level="info")
    return 0


def page_urls(base: str, operator_token: str, supervisor_token: str, viz: bool) -> list[str]:
    """The ready-to-click URLs. The token goes after ``#``: a fragment never leaves the
    browser (no request line, no access log, no Referer); the page exchanges it for a
    session cookie and clears it (frontend/session.js)."""
    lines = [
        f"  operator:   {base}/#token={operator_token}",
        f"  supervisor: {base}/#token={supervisor_token}",
        f"  API docs:   {base}/docs",
    ]
    if viz:  # full-screen 3D view, read-only, through this port (viser: loopback only)
        lines.append(f"  3D view:    {base}/#token={supervisor_token}&view=3d")
    return lines


def _bench(args: argparse.Namespace, extra: Sequence[str]) -> int:
    from rigconsole.bench.registry import BENCHES, WITH_OPTIONS

    if args.name not in BENCHES:
        print(f"unknown bench {args.name!r}; known: {', '.join(sorted(BENCHES))}", file=sys.stderr)
        return 2
    if extra and args.name not in WITH_OPTIONS:
        print(f"bench {args.name!r} takes only --quick; got {' '.join(extra)}", file=sys.stderr)
        return 2
    kwargs = {"argv": list(extra)} if args.name in WITH_OPTIONS else {}
    for line in BENCHES[args.name](quick=args.quick, **kwargs):
        print(json.dumps(line), flush=True)
    return 0


def _calibrate(args: argparse.Namespace) -> int:
    """Record against a flat target, fit, print the residuals (JSON lines, the last a
    summary), and with ``--save FILE`` write the tables into FILE keeping its comments."""
    from rigconsole.config import load_config
    from rigconsole.services.calibration_run import residuals, run, save_tables

    cfg = load_config(Path(args.config) if args.config else None)
    cals, pairs, text = run(cfg, readings_per_distance=args.readings)
    worst = 0.0
    for sensor, cal, sensor_pairs in zip(cfg.rig.range.sensors, cals, pairs, strict=True):
        res = residuals(cal, sensor_pairs)
        worst = max(worst, res["rms_m"] or 0.0)
        print(json.dumps({"sensor": sensor.adc_channel, **res}), flush=True)
    saved = save_tables(Path(args.save), text) if args.save else []
    print(json.dumps({"summary": True, "worst_rms_m": worst, "saved_channels": saved,
                      "saved_to": args.save}), flush=True)  # fmt: skip
    if not args.save:
        print(text, file=sys.stderr)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    logging.basicConfig(
        level=logging.INFO, format="%(asctime)s %(levelname)s %(name)s: %(message)s"
    )
    parser = argparse.ArgumentParser(prog="rigconsole")
    sub = parser.add_subparsers(dest="command", required=True)
    serve = sub.add_parser("serve", help="start the console (simulated rig by default)")
    serve.add_argument("--config", help="a TOML file layered over config/ defaults")
    serve.add_argument("--host", help="bind address (default 127.0.0.1)")
    serve.add_argument("--port", type=int, help="web port (default 8000)")
    bench = sub.add_parser("bench", help="run a benchmark; prints JSON lines")
    bench.add_argument("name")
    bench.add_argument("--quick", action="store_true", help="smaller sizes, for a smoke run")
    cal = sub.add_parser("calibrate", help="fit the range sensors' tables against a flat target")
    cal.add_argument("--config", help="a TOML file layered over config/ defaults")
    cal.add_argument("--readings", type=int, default=8, help="readings per distance (8)")
    cal.add_argument("--save", help="write the tables into this config file (comments kept)")
    # a bench's own options (``bench load --seconds 10``) pass through to it
    args, extra = parser.parse_known_args(argv)
    if args.command == "calibrate":
        if extra:
            parser.error(f"unrecognized arguments: {' '.join(extra)}")
        return _calibrate(args)
    if args.command == "serve":
        if extra:
            parser.error(f"unrecognized arguments: {' '.join(extra)}")
        return _serve(args)
    return _bench(args, extra)


if __name__ == "__main__":
    raise SystemExit(main())
