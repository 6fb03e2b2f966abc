"""``auv fault``: ask a running daemon to inject a fault into one of its emulated devices.
Speaks zenoh only (``cmd/fault``); the vehicle validates the fault and acknowledges it."""

from __future__ import annotations

import json

from shore.client import command_sync, session


def send_fault(connect: str, vehicle: str, fault: dict, timeout: float = 3.0, tls_dir=None,
               identity: str | None = None) -> tuple[int, list[dict]]:
    """Send one ``cmd/fault``; print the reply as JSON; (0 if acknowledged else 1, replies).
    ``tls_dir`` / ``identity``: mTLS as every shore tool (``shore.client.session``)."""
    s = session(connect, tls_dir=tls_dir, identity=identity)
    try:
        acks = command_sync(s, f"auv/{vehicle}/cmd/fault", fault, timeout=timeout)
    finally:
        s.close()
    ok = any(a.get("ok") is True for a in acks)
    if not acks:
        print(json.dumps({"ok": False, "error": f"no reply from auv/{vehicle} within {timeout:g} s"}))
    else:
        print(json.dumps(acks[0] if len(acks) == 1 else {"ok": ok, "acks": acks}))
    return (0 if ok else 1), acks
