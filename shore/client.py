"""Shore side of the zenoh link: commands with sequence numbers and time stamps, waiting for
the vehicle's acknowledgement. Speaks zenoh only; imports nothing of the onboard runtime."""

from __future__ import annotations

import asyncio
import json
import time


from common.jsonenc import encoder as _enc
# The vehicle rejects a command whose seq is not above the last one it accepted from this
# source: derive seq from the wall clock (microseconds) so it keeps increasing across restarts.
_last_seq = 0


def session(connect: str, mode: str = "client"):
    import zenoh

    cfg = {"mode": mode, "connect": {"endpoints": [connect]},
           "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}}}
    if mode != "client":
        cfg["listen"] = {"endpoints": []}
    return zenoh.open(zenoh.Config.from_json5(json.dumps(cfg)))


def stamp(payload: dict, source: str | None = None) -> dict:
    global _last_seq
    _last_seq = max(_last_seq + 1, time.time_ns() // 1000)
    return {"seq": _last_seq, "t": time.time(), "source": source or "shore", **payload}


def command_sync(sess, key: str, payload: dict, timeout: float = 3.0) -> list[dict]:
    out = []
    for rep in sess.get(key, payload=_enc.encode(stamp(payload)), timeout=timeout):
        if rep.ok is not None:
            out.append(json.loads(rep.ok.payload.to_bytes()))
    return out


async def command(sess, key: str, payload: dict, timeout: float = 3.0) -> list[dict]:
    return await asyncio.get_running_loop().run_in_executor(None, command_sync, sess, key, payload, timeout)


async def apply_gains(connect: str, vehicle_id: str, gains) -> int:
    """Send every loop/DoF gain set; returns how many the vehicle acknowledged."""
    s = await asyncio.get_running_loop().run_in_executor(None, session, connect)
    ok = 0
    try:
        for loop in ("velocity", "pose", "position"):
            for dof in ("surge", "sway", "heave", "yaw"):
                g = gains.loop(loop)[dof]
                acks = await command(s, f"auv/{vehicle_id}/cmd/gains",
                                     {"loop": loop, "dof": dof, "kp": g.kp, "ki": g.ki, "kd": g.kd,
                                      "i_limit": min(g.i_limit, 1e6)})
                ok += any(a.get("ok") for a in acks)
    finally:
        s.close()
    return ok
