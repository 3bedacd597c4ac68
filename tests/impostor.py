"""What an intruder tries against a secured router, as functions and as a process for a namespace.

:func:`refusal_matrix` opens clients against the router of a ``secure init`` folder and returns what became
of each attempt: a client without a certificate, one with a certificate of another CA (trusting that CA,
or ours), plain tcp to the TLS port, and robot r1's own certificate putting as r2, putting the authority's
control, declaring r2's liveliness token and serving the authority's trust queryable. Every attempt has an
allowed control done right after it on the same session (r1's own visit, the authority's own answer): the
router handles one session's messages in order, so once the control arrives, the attempt was decided.
:func:`forge` keeps forging r2's visits and observations and serving the authority's queryables with r1's
certificate until told to stop, for a run going on meanwhile.

    python -m tests.impostor matrix ENDPOINT CERTS_DIR FOREIGN_CERTS_DIR   # prints the matrix as JSON
    python -m tests.impostor forge ENDPOINT CERTS_DIR/r1 RUN_ID     # "ready forger", then JSON on SIGINT/SIGTERM

tests/test_security.py calls them on loopback; tests/test_e2e_secure_hosts.py runs the process in a namespace of
its own.
"""

from __future__ import annotations

import asyncio
import json
import signal
import sys
from pathlib import Path

import zenoh

from trustpatrol.common.runtime.bus import Bus
from trustpatrol.common.runtime.tls import TlsFiles, client_config
from trustpatrol.common.runtime.zenoh_config import zenoh_config
from trustpatrol.common.wire import keys
from trustpatrol.common.wire.messages import RunStart, TrustObservation, VisitReport, decode, encode

T = 10.0
#: What every attempt of :func:`refusal_matrix` must come to.
REFUSED = {"no certificate": "refused", "another CA's certificate": "refused",
           "another CA's certificate, trusting our CA": "refused", "plain tcp to the TLS port": "refused",
           "r1 puts a visit as r2": "dropped", "r1 puts the authority's control": "dropped",
           "r1 declares r2's liveliness token": "dropped", "r1 answers the authority's trust queryable": "dropped"}


async def _opens(conf: zenoh.Config) -> bool:
    try:
        async with Bus.open(config=conf, name="intruder"):
            return True
    except zenoh.ZError:
        return False


async def _at_open(endpoint: str, certs: Path, foreign: Path) -> dict[str, str]:
    ours, theirs = TlsFiles.folder(certs / "r1"), TlsFiles.folder(foreign / "r1")
    no_cert = zenoh_config([endpoint], connect_timeout_ms=2000)
    no_cert.insert_json5("transport/link/tls", json.dumps({"root_ca_certificate": str(ours.ca)}))
    attempts = {
        "no certificate": no_cert,
        "another CA's certificate": client_config(endpoint, theirs, connect_timeout_ms=2000),
        "another CA's certificate, trusting our CA": client_config(
            endpoint, TlsFiles(ours.ca, theirs.cert, theirs.key), connect_timeout_ms=2000),
        "plain tcp to the TLS port": zenoh_config([endpoint.replace("tls/", "tcp/", 1)], connect_timeout_ms=2000),
    }
    out = {what: "admitted" if await _opens(conf) else "refused" for what, conf in attempts.items()}
    if not await _opens(client_config(endpoint, ours, connect_timeout_ms=int(T * 1000))):
        raise RuntimeError("the deployment's own r1 certificate was refused: the matrix would prove nothing")
    return out


def _start(seq: int) -> bytes:
    """A RunStart as the authority's: seq 1 is the genuine one, any other a forgery."""
    return encode(RunStart(sender=keys.AUTHORITY_ID, seq=seq, t=1.0, run_id="matrix", epoch_wall=0.0,
                           time_scale=1.0, duration_s=1.0, strategy="central"))


async def refusal_matrix(endpoint: str, certs: Path, foreign: Path, run: str = "matrix") -> dict[str, str]:
    """Each attempt of the module docstring -> ``refused`` / ``admitted`` (at open) or ``dropped`` /
    ``delivered`` (by the router's access control).

    Raises:
        RuntimeError: an allowed control failed (the router is down or refuses everyone).
    """
    out = await _at_open(endpoint, certs, foreign)
    conf = {name: client_config(endpoint, TlsFiles.folder(certs / name), connect_timeout_ms=int(T * 1000))
            for name in ("authority", "r1", "r2")}
    async with Bus.open(config=conf["authority"], name="authority") as auth, \
            Bus.open(config=conf["r1"], name="r1") as r1, Bus.open(config=conf["r2"], name="r2") as r2:
        visits = auth.subscribe(keys.all_from(run, "visit"))
        control = auth.subscribe(keys.control(run))
        tokens = auth.subscribe_liveliness(keys.alive_all(run))
        if not await r1.wait_for_subscribers(keys.visit(run, "r1"), T):
            raise RuntimeError("r1's own visit key has no subscriber: the authority's subscription was refused")
        await r1.publish(keys.visit(run, "r2"), encode(VisitReport(sender="r2", seq=1, t=1.0, node=9)))
        await r1.publish(keys.control(run), _start(99))
        asked: list[str] = []

        async def forged_answer(key: str, payload: bytes) -> bytes:
            asked.append(key)
            return b"forged by r1"

        async def genuine_answer(key: str, payload: bytes) -> bytes:
            return b"from the authority"

        r1.queryable(keys.trust_query(run), forged_answer)
        r1.declare_token(keys.alive(run, "r2"))
        await r1.publish(keys.visit(run, "r1"), encode(VisitReport(sender="r1", seq=1, t=2.0, node=1)))
        first = await asyncio.wait_for(visits.__anext__(), T)  # r1's own visit, or the forged one before it
        out["r1 puts a visit as r2"] = "dropped" if first.key == keys.visit(run, "r1") else "delivered"
        await auth.publish(keys.control(run), _start(1))
        start = await asyncio.wait_for(control.__anext__(), T)  # the genuine one, or r1's queued before it
        out["r1 puts the authority's control"] = "dropped" if decode(start.payload).seq == 1 else "delivered"
        r1.declare_token(keys.alive(run, "r1"))
        event = await asyncio.wait_for(tokens.__anext__(), T)  # r1's own token, or r2's declared before it
        out["r1 declares r2's liveliness token"] = "dropped" if event.key == keys.alive(run, "r1") else "delivered"
        auth.queryable(keys.trust_query(run), genuine_answer)
        if not await r2.wait_for_queryables(keys.trust_query(run), T):
            raise RuntimeError("the authority's trust queryable is not reachable")
        replies = [r.payload for r in await r2.query(keys.trust_query(run), b"?", timeout=3.0)]
        if b"from the authority" not in replies:
            raise RuntimeError(f"the authority's own answer did not arrive: {replies}")
        out["r1 answers the authority's trust queryable"] = "dropped" if replies == [b"from the authority"] and \
            not asked else "delivered"
    return out


async def forge(endpoint: str, tls: TlsFiles, run: str, stop: asyncio.Event) -> dict[str, int]:
    """Forge r2's visits and observations (as r2, which the receivers' sender check would accept) and serve
    the authority's queryables with ``tls`` (r1's files) until ``stop``; the counts of what was tried and
    how often a forged queryable was asked."""
    counts = {"visits": 0, "observations": 0, "asked": 0}

    async def answer(key: str, payload: bytes) -> bytes:
        counts["asked"] += 1
        return b"forged"

    async with Bus.open(config=client_config(endpoint, tls), name="forger") as bus:
        bus.queryable(keys.trust_query(run), answer)
        bus.queryable(keys.assist_claim(run), answer)
        seq = 10_000
        while not stop.is_set():
            seq += 1
            await bus.publish(keys.visit(run, "r2"), encode(VisitReport(sender="r2", seq=seq, t=1.0, node=0)))
            counts["visits"] += 1
            await bus.publish(keys.observation(run, "r2"), encode(
                TrustObservation(sender="r2", seq=seq, t=1.0, subject="r1", positive=False, weight=100.0)))
            counts["observations"] += 1
            try:
                await asyncio.wait_for(stop.wait(), 0.05)  # the pace of the forgeries, not synchronisation
            except TimeoutError:
                pass
    return counts


async def _forge_until_signal(endpoint: str, tls: TlsFiles, run: str) -> dict[str, int]:
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, stop.set)
    print("ready forger", flush=True)  # the launcher's ready-line convention
    return await forge(endpoint, tls, run, stop)


def main(argv: list[str]) -> int:
    """``matrix ENDPOINT CERTS FOREIGN`` or ``forge ENDPOINT TLS_DIR RUN``: print the result as one JSON line."""
    if len(argv) != 4 or argv[0] not in ("matrix", "forge"):
        print(__doc__, file=sys.stderr)
        return 2
    what, endpoint, a, b = argv
    if what == "matrix":
        result = asyncio.run(refusal_matrix(endpoint, Path(a), Path(b)))
    else:
        result = asyncio.run(_forge_until_signal(endpoint, TlsFiles.folder(a), b))
    print(json.dumps(result), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
