"""A minimal client of the rehab state bus, with nothing but ``eclipse-zenoh`` and ``json``.

It finds the stations by their liveliness tokens, asks each for its status, follows their state
for a few seconds (printing the interaction force and counting lost samples from ``seq``), and
can send one command.

    python examples/bus_client.py                                   # a station on this host
    python examples/bus_client.py --connect tcp/10.0.0.5:7447 --seconds 10
    python examples/bus_client.py --config docs/zenoh/therapist.json5 --command '{"op": "estop"}'

Key expressions and payloads: docs/bus.md. Without ``--config`` the client connects without
credentials, which a station secured with docs/zenoh/station.json5 refuses.
"""

from __future__ import annotations

import argparse
import json
import time

import zenoh


def open_client(connect: str, config_file: str | None) -> zenoh.Session:
    """A client-mode session to ``connect``; credentials (user/password, TLS) from the file."""
    config = zenoh.Config.from_file(config_file) if config_file else zenoh.Config()
    config.insert_json5("mode", '"client"')
    config.insert_json5("connect/endpoints", json.dumps([connect]))
    config.insert_json5("scouting/multicast/enabled", "false")
    return zenoh.open(config)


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
    connect: str = "tcp/127.0.0.1:7447",
    config: str | None = None,
    seconds: float = 3.0,
    cmd: str | None = None,
) -> int:
    try:
        session = open_client(connect, config)
    except zenoh.ZError:
        print(
            f"cannot connect to {connect}: no station or router there, or it refused the credentials"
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


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--connect", default="tcp/127.0.0.1:7447", help="station or router endpoint"
    )
    parser.add_argument("--config", help="Zenoh client configuration with credentials (JSON5)")
    parser.add_argument("--seconds", type=float, default=3.0, help="how long to follow the state")
    parser.add_argument("--command", help="one JSON command for the first station")
    args = parser.parse_args()
    raise SystemExit(main(args.connect, args.config, args.seconds, args.command))
