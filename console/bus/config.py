"""Zenoh configurations of the bus: secure defaults, loading a file, and the command-channel check.

Defaults (applied wherever the user's file leaves a setting at Zenoh's own default):

- a station is a ``peer`` listening on ``tcp/127.0.0.1:7447`` only (nothing off this host);
- clients connect to ``tcp/127.0.0.1:7447``; a router listens there;
- multicast scouting is off (nothing announces itself on the LAN, nothing joins by itself);
- the receive buffer for one message is 1 MiB, so an oversized query cannot take memory;
- Zenoh's shared-memory transport is off: between two processes of one host it hands payloads
  over in shared memory around that buffer, so it let queries of up to its 16 MiB pool through.

``--zenoh-config FILE`` is a standard Zenoh JSON5 configuration (endpoints, TLS, user/password,
access control). Relative file paths inside it (credential dictionary, certificates, keys) are
taken relative to the file's folder when the file is there, so a configuration folder can be
used from any working directory.

The command channel is refused unless the configuration authenticates every client
(user/password dictionary, or mutual TLS on TLS-only endpoints) and its access-control policy,
denying by default, lets only the therapist role query ``rehab/<station>/cmd`` (``check_commands``).
"""

from __future__ import annotations

import json
import re
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import zenoh

from console.bus.keys import BusConfigError, StationKeys

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
MAX_MESSAGE_BYTES = 1 << 20
"""The largest message a session of the bus receives [bytes]; its transport drops larger ones."""
ENDPOINT_FORM = f"<protocol>/<host>:<port>, e.g. {DEFAULT_ENDPOINT}"
COMMAND_ROLE = "therapist"
"""Subject id (in ``access_control.subjects``) of the role that may command; ``therapist-*`` ids
count as the same role (e.g. one subject per clinic)."""

_PATH_FIELDS = (
    "transport/auth/usrpwd/dictionary_file",
    "transport/auth/pubkey/public_key_file",
    "transport/auth/pubkey/private_key_file",
    "transport/auth/pubkey/known_keys_file",
    "transport/link/tls/root_ca_certificate",
    "transport/link/tls/listen_private_key",
    "transport/link/tls/listen_certificate",
    "transport/link/tls/connect_private_key",
    "transport/link/tls/connect_certificate",
)
_AUTHENTICATED_PROTOCOLS = ("tls/", "quic/")


class BusSecurityError(BusConfigError):
    """The configuration does not secure what was asked of it (the command channel)."""


_RUST_LOCATION = re.compile(r"\s+at\s+\S+\.rs:\d+(?::\d+)?\.?")
_JSON5_MESSAGE = re.compile(
    r'Message \{ msg: "(?P<msg>.*?)", location: (?:Some\(Location \{ line: (?P<line>\d+), '
    r"column: (?P<column>\d+) \}\)|None) \}",
    re.DOTALL,
)
_PARSER_MESSAGE = re.compile(
    r"^\s*-->\s*(?P<line>\d+):(?P<column>\d+).*?\n\s*=\s*(?P<msg>.*)$", re.DOTALL
)
_IP_PROTOCOLS = ("tcp", "udp", "tls", "quic", "ws")


def zenoh_reason(error: BaseException | str) -> str:
    """A Zenoh error's text as a user may read it: without the Rust source locations
    (``at /root/.cargo/.../endpoint.rs:615.``) and the parser's debug wrapping."""
    text = _RUST_LOCATION.sub("", str(error))

    def message(match: re.Match[str]) -> str:
        where = f" (line {match['line']}, column {match['column']})" if match["line"] else ""
        return match["msg"].strip() + where

    text = _JSON5_MESSAGE.sub(message, text)
    text = _PARSER_MESSAGE.sub(message, text)  # a syntax error, drawn over several lines
    text = re.sub(r"^Json5Err\((.*)\)$", r"\1", text.strip(), flags=re.DOTALL)
    return " ".join(text.split())


def check_endpoint(endpoint: object, option: str = "endpoint") -> str:
    """``endpoint`` if Zenoh can parse it (and, for IP protocols, it ends in a port), else
    BusConfigError naming ``option``, the value and the expected form."""
    problem = None
    if not isinstance(endpoint, str):
        problem = "not text"
    else:
        try:
            zenoh.Config().insert_json5("connect/endpoints", json.dumps([endpoint]))
        except zenoh.ZError:
            problem = ""
        else:
            protocol, _, address = endpoint.partition("/")
            address = re.split(r"[?#]", address, maxsplit=1)[0]
            host, colon, port = address.rpartition(":")
            if protocol in _IP_PROTOCOLS:
                if not (colon and host and port.isdigit()):
                    problem = "no port"
                elif int(port) > 65535:
                    problem = f"port {port} is beyond 65535"
    if problem is None:
        return str(endpoint)
    raise BusConfigError(
        f"{option} {endpoint!r} is not a Zenoh endpoint"
        + (f" ({problem})" if problem else "")
        + f": expected {ENDPOINT_FORM}"
    )


def check_endpoints(endpoints: Iterable[object] | None, option: str = "endpoint") -> list[str]:
    """Every endpoint checked by ``check_endpoint``; the first bad one raises."""
    return [check_endpoint(e, option) for e in endpoints or []]


def get(config: zenoh.Config, key: str) -> Any:
    """A configuration value as Python data (None where unset)."""
    return json.loads(config.get_json(key))


def _put(config: zenoh.Config, key: str, value: Any) -> None:
    config.insert_json5(key, json.dumps(value))


def load(path: str | Path | None) -> zenoh.Config:
    """The Zenoh configuration in ``path`` (JSON5, JSON or YAML), or Zenoh's defaults for None.

    Raises BusConfigError naming the file when it is missing or Zenoh cannot parse it.
    """
    if path is None:
        return zenoh.Config()
    file = Path(path)
    if not file.is_file():
        raise BusConfigError(f"zenoh_config: no such file {str(file)!r}")
    try:
        config = zenoh.Config.from_file(str(file))
    except zenoh.ZError as exc:
        raise BusConfigError(
            f"zenoh_config: {file} is not a valid Zenoh configuration: {zenoh_reason(exc)}"
        ) from None
    folder = file.resolve().parent
    for key in _PATH_FIELDS:
        value = get(config, key)
        if isinstance(value, str) and value and not Path(value).is_absolute():
            candidate = folder / value
            if candidate.exists():
                _put(config, key, str(candidate))
    return config


def _is_default(config: zenoh.Config, key: str) -> bool:
    return get(config, key) == get(zenoh.Config(), key)


def _secure_defaults(
    config: zenoh.Config, mode: str, endpoints_key: str, endpoints: Sequence[str]
) -> None:
    if get(config, "mode") is None:
        _put(config, "mode", mode)
    if _is_default(config, endpoints_key):
        _put(config, endpoints_key, list(endpoints))
    if get(config, "scouting/multicast/enabled") is None:
        _put(config, "scouting/multicast/enabled", False)
    if _is_default(config, "transport/link/rx/max_message_size"):
        _put(config, "transport/link/rx/max_message_size", MAX_MESSAGE_BYTES)
    if _is_default(config, "transport/shared_memory/enabled"):
        # Payloads a shared-memory transport hands over between two processes of this host
        # bypass the receive buffer's limit: 8 MiB commands reached the station with it on.
        _put(config, "transport/shared_memory/enabled", False)


def station_config(path: str | Path | None = None) -> zenoh.Config:
    """A station's session configuration: the file's settings over the secure defaults."""
    config = load(path)
    _secure_defaults(config, "peer", "listen/endpoints", [DEFAULT_ENDPOINT])
    return config


def client_config(
    path: str | Path | None = None, connect: Sequence[str] | None = None
) -> zenoh.Config:
    """A client's configuration (``rehab sub/record/cmd``); ``connect`` replaces the file's
    endpoints.

    Raises:
        BusConfigError: a bad file, or an entry of ``connect`` that is not an endpoint.
    """
    connect = check_endpoints(connect, "connect endpoint")
    config = load(path)
    _secure_defaults(config, "client", "connect/endpoints", [DEFAULT_ENDPOINT])
    if connect:
        _put(config, "connect/endpoints", connect)
    return config


def router_config(
    path: str | Path | None = None, listen: Sequence[str] | None = None
) -> zenoh.Config:
    """A router's configuration (``rehab router``); ``listen`` replaces the file's endpoints.

    Raises:
        BusConfigError: a bad file, or an entry of ``listen`` that is not an endpoint.
    """
    listen = check_endpoints(listen, "listen endpoint")
    config = load(path)
    _secure_defaults(config, "router", "listen/endpoints", [DEFAULT_ENDPOINT])
    if listen:
        _put(config, "listen/endpoints", listen)
    return config


def listen_endpoints(config: zenoh.Config) -> list[str]:
    """The endpoints a session of this configuration listens on (for its mode)."""
    value = get(config, "listen/endpoints")
    if isinstance(value, dict):
        value = value.get(get(config, "mode") or "peer", [])
    return [str(v) for v in value or []]


def _is_therapist(subject_id: str) -> bool:
    return subject_id == COMMAND_ROLE or subject_id.startswith(COMMAND_ROLE + "-")


def _grants_query(rule: dict[str, Any], key: str) -> bool:
    """Whether ``rule`` may let a query on ``key`` into this session (over-approximated)."""
    if rule.get("permission") != "allow" or "query" not in (rule.get("messages") or []):
        return False
    flows = rule.get("flows")
    if flows is not None and "ingress" not in flows:
        return False
    return any(zenoh.KeyExpr(k).intersects(key) for k in rule.get("key_exprs") or [])


def command_subjects(acl: dict[str, Any], key: str) -> set[str]:
    """Subject ids some policy allows to query ``key`` (deny rules are not subtracted).

    Any allow rule whose key expressions intersect ``key`` counts, so a broad grant such as
    ``rehab/**`` to viewers is caught even where a narrower deny would win in Zenoh: the check
    errs on the side of refusing.
    """
    rules = {r.get("id"): r for r in acl.get("rules") or []}
    allowed: set[str] = set()
    for policy in acl.get("policies") or []:
        if any(r in rules and _grants_query(rules[r], key) for r in policy.get("rules") or []):
            allowed.update(policy.get("subjects") or [])
    return allowed


def command_problems(config: zenoh.Config, station: str) -> list[str]:
    """Why ``config`` may not carry the command channel of ``station`` (empty when it may)."""
    key = StationKeys(station).cmd
    problems: list[str] = []
    mode = get(config, "mode") or "peer"
    if mode == "client":
        problems.append(
            "mode is 'client': the station must accept its clients itself (mode 'peer' or "
            "'router') so that its own access-control policy applies to them"
        )
    dictionary = get(config, "transport/auth/usrpwd/dictionary_file")
    usrpwd = isinstance(dictionary, str) and bool(dictionary)
    endpoints = listen_endpoints(config)
    mtls = get(config, "transport/link/tls/enable_mtls") is True and bool(endpoints)
    mtls = mtls and all(e.startswith(_AUTHENTICATED_PROTOCOLS) for e in endpoints)
    if not (usrpwd or mtls):
        problems.append(
            "clients are not authenticated: set transport.auth.usrpwd.dictionary_file, or "
            "transport.link.tls.enable_mtls with only tls/ or quic/ listen endpoints"
        )
    acl = get(config, "access_control") or {}
    if acl.get("enabled") is not True:
        problems.append("access_control.enabled must be true")
        return problems
    if acl.get("default_permission") != "deny":
        problems.append("access_control.default_permission must be 'deny'")
    allowed = command_subjects(acl, key)
    if not any(_is_therapist(s) for s in allowed):
        problems.append(f"no access-control policy lets the {COMMAND_ROLE!r} subject query {key}")
    others = sorted(s for s in allowed if not _is_therapist(s))
    if others:
        problems.append(f"subjects {others} may query {key}; only {COMMAND_ROLE!r} may")
    subjects = {s.get("id"): s for s in acl.get("subjects") or []}
    for subject_id in sorted(s for s in allowed if _is_therapist(s)):
        subject = subjects.get(subject_id, {})
        names = bool(subject.get("usernames")) and usrpwd
        certs = bool(subject.get("cert_common_names")) and mtls
        if not (names or certs):
            problems.append(
                f"subject {subject_id!r} must be identified by authenticated usernames "
                "(with a usrpwd dictionary) or cert_common_names (with mutual TLS)"
            )
    return problems


def check_commands(config: zenoh.Config, station: str) -> None:
    """Raise BusSecurityError listing every reason the command channel may not be opened."""
    problems = command_problems(config, station)
    if problems:
        raise BusSecurityError(
            "the command channel (--bus-commands) is refused: "
            + "; ".join(problems)
            + " (see docs/bus.md, 'Security', and docs/zenoh/station.json5)"
        )


def describe(endpoints: Iterable[str]) -> str:
    """Endpoints as one line of text, for messages."""
    return ", ".join(endpoints) or "(no endpoint)"
