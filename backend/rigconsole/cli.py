"""``rigconsole serve``, ``rigconsole bench NAME`` and ``rigconsole hw check-arm``."""

from __future__ import annotations

import argparse
import json
import logging
import sys
import time
from collections.abc import Sequence
from pathlib import Path

from rigconsole.config import ConfigError


def _serve(args: argparse.Namespace) -> int:
    import asyncio

    from pydantic import ValidationError

    from rigconsole import serving
    from rigconsole.app import create_app, effective_config
    from rigconsole.settings import Settings

    overrides: dict[str, object] = {}
    if args.config:
        overrides["config_file"] = Path(args.config)
    if args.host:
        overrides["host"] = args.host
    if args.port is not None:
        overrides["port"] = args.port
    for name in ("certfile", "keyfile", "data_dir"):
        if getattr(args, name):
            overrides[name] = Path(getattr(args, name))
    if args.self_signed:
        overrides["tls_self_signed_host"] = args.self_signed
    if args.redirect_http_port is not None:
        overrides["http_redirect_port"] = args.redirect_http_port
    if args.trusted_proxy:
        overrides["trusted_proxies"] = args.trusted_proxy
    try:
        settings = Settings(**overrides)  # type: ignore[arg-type]
        settings, generated = settings.with_generated_tokens()
        cfg = effective_config(settings)
        tls = serving.tls_files(settings, cfg.storage.db_path)
        app = create_app(settings, config=cfg)
    except (ConfigError, ValidationError, ValueError, OSError) as exc:
        print(f"rigconsole: refused to start: {exc}", file=sys.stderr)
        return 2
    scheme = "https" if tls is not None else "http"
    host = settings.tls_self_signed_host or settings.host
    base = f"{scheme}://{host}:{settings.port}"
    note = "generated for this run" if generated else "from the environment"
    print(f"rigconsole {base}  (tokens {note})", flush=True)
    for line in serving.start_lines(settings, tls):
        print(line, flush=True)
    for line in page_urls(base, settings.operator_token, settings.supervisor_token, settings.viz):
        print(line, flush=True)
    asyncio.run(serving.serve(app, settings, tls))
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


def _hw(args: argparse.Namespace) -> int:
    from rigconsole.config import load_config
    from rigconsole.hw_check import run_check_arm

    if args.yes and not args.emulate:
        print("--yes is for --emulate only: on the arm every step is confirmed by a person",
              file=sys.stderr)  # fmt: skip
        return 2
    cfg = load_config(Path(args.config) if args.config else None)
    stamp = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime())
    report = Path(args.report or f"check-arm-{stamp}.json")

    def yes(prompt: str) -> str:  # confirm every step; accept each default value
        answer = "y" if prompt.endswith("[y/N] ") else ""
        print(prompt + answer)
        return answer

    ask = yes if args.yes else input
    outcome = run_check_arm(cfg, report, emulate=args.emulate, ask=ask, say=print)
    return 0 if outcome == "passed" else 1


def _record(args: argparse.Namespace) -> int:
    """``rigconsole record info FILE``: channels, message counts, duration (recording/)."""
    from pathlib import Path

    from rigconsole.recording.inspect import format_info, info

    path = Path(args.file)
    if not path.is_file():
        print(f"no such file: {path}", file=sys.stderr)
        return 2
    got = info(path)
    print(json.dumps(got) if args.json else format_info(got))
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
    serve.add_argument("--certfile", help="serve HTTPS with this PEM certificate (chain)")
    serve.add_argument("--keyfile", help="... and this PEM private key")
    serve.add_argument(
        "--self-signed",
        metavar="HOST",
        help="serve HTTPS with a self-signed certificate for HOST (made once, in the data dir)",
    )
    serve.add_argument("--data-dir", help="where a generated certificate goes (default: the db's)")
    serve.add_argument(
        "--redirect-http-port",
        type=int,
        help="with HTTPS: also listen for plain HTTP here, only to redirect to HTTPS",
    )
    serve.add_argument(
        "--trusted-proxy",
        action="append",
        metavar="IP",
        help="believe X-Forwarded-For/-Proto from this reverse proxy address (repeatable)",
    )
    bench = sub.add_parser("bench", help="run a benchmark; prints JSON lines")
    bench.add_argument("name")
    bench.add_argument("--quick", action="store_true", help="smaller sizes, for a smoke run")
    hw = sub.add_parser("hw", help="hardware procedures")
    hw_sub = hw.add_subparsers(dest="hw_command", required=True)
    check = hw_sub.add_parser("check-arm", help="the supervised first run of the ER-4u driver")
    check.add_argument("--config", help="a TOML file layered over config/ defaults")
    check.add_argument("--report", help="where the JSON report goes")
    check.add_argument("--emulate", action="store_true", help="rehearse on the emulator")
    check.add_argument("--yes", action="store_true", help="answer yes (with --emulate only)")
    record = sub.add_parser("record", help="flight recordings (MCAP)")
    record_sub = record.add_subparsers(dest="action", required=True)
    record_info = record_sub.add_parser("info", help="channels, message counts and duration")
    record_info.add_argument("file")
    record_info.add_argument("--json", action="store_true", help="one JSON object")
    cal = sub.add_parser("calibrate", help="fit the range sensors' tables against a flat target")
    cal.add_argument("--config", help="a TOML file layered over config/ defaults")
    cal.add_argument("--readings", type=int, default=8, help="readings per distance (8)")
    cal.add_argument("--save", help="write the tables into this config file (comments kept)")
    # a bench's own options (``bench load --seconds 10``) pass through to it
    args, extra = parser.parse_known_args(argv)
    if args.command in ("hw", "record", "calibrate") and extra:
        parser.error(f"unrecognized arguments: {' '.join(extra)}")
    if args.command == "hw":
        return _hw(args)
    if args.command == "record":
        return _record(args)
    if args.command == "calibrate":
        return _calibrate(args)
    if args.command == "serve":
        if extra:
            parser.error(f"unrecognized arguments: {' '.join(extra)}")
        return _serve(args)
    return _bench(args, extra)


if __name__ == "__main__":
    raise SystemExit(main())
