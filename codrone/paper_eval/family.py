"""Flights that are the same flight up to their first VLM session, flown that far once.

``codrone``, ``codrone-novlm`` and ``codrone-mappilot`` at one (world, seed, speed, trace)
fly the same scheduler, CAA, depth network and invocation triggers; they differ only in
what their VLM module does in a session (the stand-in's perception pilot, the ablation's
hover, the map pilot). Until the first trigger fires they are one flight, decision for
decision, and so are ``codrone-paper`` and ``codrone-paper-novlm``. Such a **family**
(:func:`family_key`: specs equal but for ``method`` and the options in
:data:`BRANCH_OPTIONS`) is flown as one: its first member flies; at the flight's branch
point (:class:`codrone.sim.flight.SimFlight`: just before the first session, or before the
record when none runs) the process forks once per other member; each child takes its
member's VLM module, flies on to its own end and hands its result back through a pipe.
The parent waits for each child in turn, so a family keeps to one busy process, then
flies on as the first member.

Each result is what flying that member alone gives: ``tests/test_family.py`` holds them
equal field for field, but for the wall-clock ones. A result's ``wall_s`` is what the
member would have cost alone (the shared prefix's wall plus its own tail's);
``shared_prefix_wall_s`` says how much of it the family shared. This module is not part of
the flights' code version (:func:`codrone.paper_eval.store.code_version`): it changes how
a flight is flown, not what it records.

``os.fork`` after PyBullet, onnxruntime and the BLAS pools are up: a flight process runs
one thread that works and no session's event loop exists yet at the branch point, but
onnxruntime sessions made with its default thread count (the depth network's) own idle
pool threads, which the child does not have. Destroying such a session in the child waits
on a condition variable its parent's pool thread was waiting on at the fork: forever
(seen in a grid run: a finished flight's session, collected as garbage in the child).
So the child never destroys what it inherited (:func:`_keep_inherited`) and ends with
``os._exit``; and the parent gives up on a child that sends nothing for
:data:`CHILD_TIMEOUT_S` (the member is then an error, flown again by the next run). The
pool's spawned workers run families; Ray's workers run threads of their own, so the Ray
path flies every member alone.
"""

from __future__ import annotations

import gc
import json
import os
import pickle
import select
import signal
import time
import traceback
from typing import Any

from codrone.paper_eval.grid import FlightSpec

# The options in which the members of a family differ: what the VLM module does in a
# session. Everything else (the invocation triggers included) is the same flight.
BRANCH_OPTIONS = ("vlm", "vlm_pilot")

# How long the parent waits for a member's process to send its result. A 300 s member
# costs about a minute of wall here; this bound is for a child that will never answer.
CHILD_TIMEOUT_S = 3600.0

# What a child inherited and must never destroy (see the module's docstring).
_INHERITED: list[Any] = []


def family_key(spec: FlightSpec) -> str | None:
    """What ``spec`` shares with its family's other members, or None when it flies alone
    (a plain policy, no VLM module, or a recorded timeline)."""
    opts = dict(spec.options)
    if spec.timeline or opts.get("scheduler") in (None, "", "none"):
        return None
    if str(opts.get("vlm", "off")).strip().lower() in ("off", ""):
        return None
    shared = spec.to_dict()
    shared.pop("method")
    shared["options"] = {k: v for k, v in opts.items() if k not in BRANCH_OPTIONS}
    return json.dumps(shared, sort_keys=True, default=str)


def group_families(spec_dicts: list[dict[str, Any]]) -> list[list[dict[str, Any]]]:
    """``spec_dicts`` as families, in the order of each family's first member (a spec with
    no family is a family of one)."""
    groups: dict[str, list[dict[str, Any]]] = {}
    out: list[list[dict[str, Any]]] = []
    for d in spec_dicts:
        key = family_key(FlightSpec.from_dict(d))
        if key is None:
            out.append([d])
        elif key in groups:
            groups[key].append(d)
        else:
            groups[key] = [d]
            out.append(groups[key])
    return out


def _error(spec: dict[str, Any], exc: BaseException) -> dict[str, Any]:
    return {"spec": spec, "error": f"{type(exc).__name__}: {exc}",
            "traceback": traceback.format_exc()}  # fmt: skip


def _write_all(fd: int, data: bytes) -> None:
    view = memoryview(data)
    while view:
        written = os.write(fd, view)
        view = view[written:]


def _read_all(fd: int, timeout_s: float | None = None) -> bytes:
    """Everything written to ``fd`` until its writer closes it; TimeoutError when nothing
    arrives for ``timeout_s``."""
    chunks = []
    while True:
        if timeout_s is not None and not select.select([fd], [], [], timeout_s)[0]:
            raise TimeoutError(f"nothing from the member's process for {timeout_s:g} s")
        chunk = os.read(fd, 1 << 16)
        if not chunk:
            return b"".join(chunks)
        chunks.append(chunk)


def _keep_inherited() -> None:
    """In a child just forked: keep every object of the parent's alive for the child's
    life. The cyclic collector leaves them alone (``gc.freeze``) and the onnxruntime
    sessions among them are held here, so neither a collection nor a dropped reference
    runs a destructor that waits on the parent's threads."""
    _INHERITED.extend(o for o in gc.get_objects() if type(o).__name__ == "InferenceSession")
    gc.freeze()  # after the search: get_objects() does not list the frozen


def _die_with_parent() -> None:
    """Linux: SIGTERM this process when its parent dies (a pool terminated mid-family),
    so no member flies on for nobody."""
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        return


class Brancher:
    """The branch point of one family's flight: forks a child per other member."""

    def __init__(self, specs: list[dict[str, Any]]) -> None:
        self.specs = specs
        self.member = 0  # which member this process flies
        self.is_child = False
        self.branched_at: float | None = None  # perf_counter at the branch point
        self.resumed_at: float | None = None  # when this process flew on from it
        self.collected: dict[int, dict[str, Any]] = {}  # the children's outs, by member
        self._pipe: int | None = None
        self.vlm: Any = None  # the child's own VLM module

    def __call__(self, flight: Any) -> None:
        self.branched_at = time.perf_counter()
        for i in range(1, len(self.specs)):
            read_fd, write_fd = os.pipe()
            pid = os.fork()
            if pid == 0:
                _die_with_parent()
                _keep_inherited()
                os.close(read_fd)
                self.member, self.is_child, self._pipe = i, True, write_fd
                self.resumed_at = time.perf_counter()
                self.vlm = self._take_vlm(flight, self.specs[i])
                return
            os.close(write_fd)
            self.collected[i] = self._receive(pid, read_fd, self.specs[i])
        self.resumed_at = time.perf_counter()

    @staticmethod
    def _take_vlm(flight: Any, spec_dict: dict[str, Any]) -> Any:
        """Give ``flight`` the VLM module of ``spec_dict``, holding the triggers' state so
        far (the same observations: the invocation parameters must be the same)."""
        from codrone.paper_eval.flight import spec_vlm

        mine = spec_vlm(FlightSpec.from_dict(spec_dict), flight.world)
        if mine is None or flight.vlm is None:
            raise RuntimeError("a family member without a VLM module")
        if mine.params.invocation != flight.vlm.params.invocation:
            raise RuntimeError("family members with different invocation triggers")
        if flight.vlm.stats.sessions:
            raise RuntimeError("branched after a VLM session ran")
        mine.strategy = flight.vlm.strategy
        flight.vlm = mine
        return mine

    @staticmethod
    def _receive(pid: int, fd: int, spec: dict[str, Any],
                 timeout_s: float = CHILD_TIMEOUT_S) -> dict[str, Any]:  # fmt: skip
        try:
            data = _read_all(fd, timeout_s)
        except TimeoutError as exc:
            os.kill(pid, signal.SIGKILL)
            os.waitpid(pid, 0)
            return {"spec": spec, "error": f"the member's process was killed: {exc}",
                    "traceback": ""}  # fmt: skip
        finally:
            os.close(fd)
        _, status = os.waitpid(pid, 0)
        if data:
            return pickle.loads(data)
        return {"spec": spec, "error": f"the member's process ended with status {status} "
                "and no result", "traceback": ""}  # fmt: skip

    def send(self, out: dict[str, Any]) -> None:
        """The child's last act: its out to the parent, then exit without running the
        parent's cleanup (the pool worker's, the interpreter's)."""
        assert self.is_child and self._pipe is not None
        try:
            _write_all(self._pipe, pickle.dumps(out))
            os.close(self._pipe)
        finally:
            os._exit(0)


def fly_family(spec_dicts: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Fly a family (its members' spec dicts); one out per member, in their order:
    ``{"spec", "result"}`` or ``{"spec", "error", "traceback"}``."""
    from codrone.paper_eval.flight import fly_spec

    brancher = Brancher(spec_dicts)
    try:
        try:
            result = fly_spec(spec_dicts[0], branch=brancher)
            out = {"spec": spec_dicts[brancher.member], "result": result}
        except Exception as exc:
            out = _error(spec_dicts[brancher.member], exc)
        finally:
            if brancher.vlm is not None:
                brancher.vlm.close()
        if "result" in out and brancher.branched_at is not None:
            res = out["result"]
            began = time.perf_counter() - res["wall_s"]  # when fly_spec's clock started
            res["wall_s"] -= brancher.resumed_at - brancher.branched_at
            res["shared_prefix_wall_s"] = brancher.branched_at - began
        if brancher.is_child:
            brancher.send(out)
    except BaseException:
        if brancher.is_child:  # never back into the parent's stack
            os._exit(1)
        raise
    outs = {0: out, **brancher.collected}
    if brancher.branched_at is None:  # failed before the branch point: nobody flew on
        reason = out.get("error", "no result")
        outs.update({i: {"spec": s, "error": f"not flown: its family failed first ({reason})",
                         "traceback": ""}
                     for i, s in enumerate(spec_dicts) if i not in outs})  # fmt: skip
    return [outs[i] for i in range(len(spec_dicts))]
