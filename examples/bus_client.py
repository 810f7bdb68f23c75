"""A minimal client of the rehab state bus, with nothing but ``eclipse-zenoh`` and ``json``.

It finds the stations by their liveliness tokens, asks each for its status, follows their state
for a few seconds (printing the interaction force and counting lost samples from ``seq``), and
can send one command.

    python examples/bus_client.py                                   # a station on this host
    python examples/bus_client.py --connect tcp/10.0.0.5:7447 --seconds 10
    python examples/bus_client.py --zenoh-config docs/zenoh/therapist.json5 \
        --command '{"op": "estop"}'

Key expressions and payloads: docs/bus.md. ``--zenoh-config`` takes a Zenoh client
configuration, as every ``rehab`` tool does: its credentials, and its endpoints unless
``--connect`` is given. Without it the client connects without credentials, which a station
secured with docs/zenoh/station.json5 refuses.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Sequence

import zenoh

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"


def client_config(connect: str | None, config_file: str | None) -> zenoh.Config:
    """A client-mode configuration: the file's credentials (user/password, TLS) and endpoints;
    ``connect`` replaces the endpoints, and without either the client goes to this host.

    Raises:
        ValueError: ``connect`` is not an endpoint.
        zenoh.ZError: the file is not a Zenoh configuration.
    """
    config = zenoh.Config.from_file(config_file) if config_file else zenoh.Config()
    config.insert_json5("mode", '"client"')
    endpoints = json.loads(config.get_json("connect/endpoints"))
    if connect is not None or not endpoints:
        try:
            config.insert_json5("connect/endpoints", json.dumps([connect or DEFAULT_ENDPOINT]))
        except zenoh.ZError:
            raise ValueError(
                f"--connect {connect!r} is not a Zenoh endpoint: expected "
                f"<protocol>/<host>:<port>, e.g. {DEFAULT_ENDPOINT}"
            ) from None
    config.insert_json5("scouting/multicast/enabled", "false")
    return config


def stations(session: zenoh.Session) -> list[str]:
    """Names of the stations alive: the middle chunk of each ``rehab/<station>/alive`` token."""
    names = {
        str(r.ok.key_expr).split("/")[1]
        for r in session.liveliness().get("rehab/*/alive", timeout=1.0)
        if r.ok
    }
    return sorted(names)


def status(session: zenoh.Session, station: str) -> dict:
    """The station's status (device, mode, parameters in force, safety, ...), {} if unanswered."""
    for reply in session.get(f"rehab/{station}/status", timeout=2.0):
        if reply.ok:
            return json.loads(reply.ok.payload.to_bytes())
    return {}


def command(session: zenoh.Session, station: str, text: str) -> dict:
    """Send one JSON command; the reply ``{"ok": true}`` or ``{"ok": false, "error": ...}``."""
    for reply in session.get(f"rehab/{station}/cmd", payload=text.encode(), timeout=2.0):
        if reply.ok:
            return json.loads(reply.ok.payload.to_bytes())
    return {"ok": False, "error": "no reply (no such station, commands off, or not permitted)"}


def follow(session: zenoh.Session, seconds: float) -> None:
    """Print about one state sample per second per station, then the totals."""
    last_seq: dict[str, int] = {}
    lost: dict[str, int] = {}
    count: dict[str, int] = {}
    last_print: dict[str, float] = {}

    def on_state(sample: zenoh.Sample) -> None:
        station = str(sample.key_expr).split("/")[1]
        state = json.loads(sample.payload.to_bytes())
        if station in last_seq and state["seq"] > last_seq[station] + 1:
            lost[station] = lost.get(station, 0) + state["seq"] - last_seq[station] - 1
        last_seq[station] = state["seq"]
        count[station] = count.get(station, 0) + 1
        now = time.monotonic()
        if now - last_print.get(station, 0.0) >= 1.0:
            last_print[station] = now
            force = state.get("force_meas_n")
            print(
                f"{station}: t={state['t']:.3f} s {state['run_state']} {state['mode']} "
                f"safety={state['safety']['state']} actuators={state['actuators']}"
                + (f" force_meas_n={force:.1f}" if isinstance(force, float) else "")
            )

    subscriber = session.declare_subscriber("rehab/*/state", on_state)
    time.sleep(seconds)
    subscriber.undeclare()
    for station in sorted(count):
        print(f"{station}: {count[station]} samples, {lost.get(station, 0)} lost")


def main(
    connect: str | None = None,
    zenoh_config: str | None = None,
    seconds: float = 3.0,
    cmd: str | None = None,
) -> int:
    """Find the stations, print their status, follow their state; 1 without a session."""
    try:
        config = client_config(connect, zenoh_config)
    except ValueError as exc:
        print(exc, file=sys.stderr)
        return 1
    except zenoh.ZError as exc:
        reason = str(exc).split(" at /")[0]  # Zenoh's text without its Rust source location
        print(f"{zenoh_config} is not a Zenoh configuration: {reason}", file=sys.stderr)
        return 1
    endpoints = ", ".join(json.loads(config.get_json("connect/endpoints")))
    try:
        session = zenoh.open(config)
    except zenoh.ZError:
        print(
            f"cannot connect to {endpoints}: no station or router there, or it refused the "
            "credentials",
            file=sys.stderr,
        )
        return 1
    with session:
        names = stations(session)
        print("stations alive:", ", ".join(names) or "none")
        for name in names:
            info = status(session, name)
            print(
                f"{name}: {info.get('device')} mode {info.get('mode')} safety {info.get('safety')} "
                f"patient {info.get('patient_profile_id')}"
            )
        if cmd is not None and names:
            print(f"{names[0]} <- {cmd}: {command(session, names[0], cmd)}")
        follow(session, seconds)
    return 0


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    """The options; ``--config`` is still taken for ``--zenoh-config``, its former name."""
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument(
        "--connect",
        metavar="ENDPOINT",
        help=f"station or router endpoint (default: the configuration's, else {DEFAULT_ENDPOINT})",
    )
    parser.add_argument(
        "--zenoh-config",
        metavar="FILE",
        help="Zenoh client configuration (JSON5): credentials, endpoints",
    )
    parser.add_argument("--config", dest="zenoh_config_alias", help=argparse.SUPPRESS)
    parser.add_argument("--seconds", type=float, default=3.0, help="how long to follow the state")
    parser.add_argument("--command", help="one JSON command for the first station")
    args = parser.parse_args(argv)
    args.zenoh_config = args.zenoh_config or args.zenoh_config_alias
    return args


if __name__ == "__main__":
    options = parse_args()
    raise SystemExit(main(options.connect, options.zenoh_config, options.seconds, options.command))
