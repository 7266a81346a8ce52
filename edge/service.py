"""``codrone edge``: the edge navigation service (paper IV-B2) over aiohttp.

Routes:

- ``POST /v1/navigate?drone=ID&t=CAPTURE_S[&depth=0|1][&v=M_S&theta=RAD]`` — body: one
  JPEG (``Content-Type: image/jpeg``), grayscale for navigation only, RGB when depth is
  wanted. Reply (JSON): ``s``, ``p``, ``occupancy`` (W values or null), ``command`` (CAA on
  the drone's filter state: the ``v`` / ``theta`` it sent, else the edge's memory of it),
  ``timings_ms`` (decode, queue, nav, depth, degage, total — server side), ``batch_size``,
  ``depth_model`` (its description: a stand-in says so).
- ``GET /healthz`` (the process can serve: 200; 503 once the micro-batcher has died),
  ``GET /readyz`` (models loaded and the micro-batcher alive: 200, else 503),
  ``GET /metrics`` (Prometheus text), ``GET /openapi.json`` (this interface as OpenAPI 3,
  :mod:`edge.openapi`).

Every bad request gets a 4xx JSON ``{"error": ..., "detail": ...}``; nothing a client
sends can take the service down. Auth: ``Authorization: Bearer <token>`` when a token is
set (constant-time comparison).

Nothing is computed for a client that has gone: a disconnect cancels the handler (aiohttp's
``handler_cancellation``, :func:`edge.server.runner_options`) and its request leaves the
micro-batcher unrun; it is counted as ``client_disconnected``. The companion sends
``Codrone-Deadline-Ms`` (how long it still waits, in ms, by its own clock): past that the
request is dropped before a model sees it (503 ``deadline_passed``). A full queue answers
503 ``overloaded`` with ``Retry-After`` at once.
"""

from __future__ import annotations

import asyncio
import contextlib
import functools
import hmac
import json
import logging
import math
import time
import weakref
from collections.abc import AsyncIterator
from dataclasses import dataclass

import numpy as np
from aiohttp import web

from edge.batcher import BatcherDead, MicroBatcher, QueueFull
from edge.config import EdgeSettings
from edge.depth.base import DepthBackend
from edge.metrics import EdgeMetrics
from edge.navigator import EdgeNavigator, NavJob, NavResult, Refused
from edge.query import ALLOWED_FIELDS, DEPTH_VALUES, DRONE_ID, RANGES
from navcore.caa import ControlState
from navcore.jpeg import ImageError, check_jpeg

log = logging.getLogger(__name__)


# The companion's deadline: milliseconds it still waits for this reply (by its clock,
# relative, so the two clocks need not agree). A minute is beyond any decision deadline.
DEADLINE_HEADER = "Codrone-Deadline-Ms"
MAX_DEADLINE_MS = 60_000.0
RETRY_AFTER = {"Retry-After": "1"}

SETTINGS = web.AppKey("settings", EdgeSettings)
METRICS = web.AppKey("metrics", EdgeMetrics)
STATE: web.AppKey[ServiceState] = web.AppKey("state")
OPENAPI = web.AppKey("openapi", dict)
# Transports of connections that passed the bearer check: the connection cap
# (edge.listener) never pushes these out for a newcomer.
TRUSTED = web.AppKey("trusted", weakref.WeakSet)

# Compact JSON: no spaces after separators (a reply is ~15 % smaller, and quicker to write).
_dumps = functools.partial(json.dumps, separators=(",", ":"))


def json_response(data: object, status: int = 200, headers=None) -> web.Response:
    return web.json_response(data, status=status, headers=headers, dumps=_dumps)


@dataclass
class ServiceState:
    navigator: EdgeNavigator | None = None
    batcher: MicroBatcher | None = None
    depth_description: str | None = None


class RequestError(Exception):
    def __init__(
        self, status: int, error: str, detail: str, headers: dict[str, str] | None = None
    ) -> None:
        super().__init__(detail)
        self.status, self.error, self.detail, self.headers = status, error, detail, headers


def _json_error(
    status: int, error: str, detail: str, headers: dict[str, str] | None = None
) -> web.Response:
    headers = dict(headers or {})
    if status == 401:
        headers["WWW-Authenticate"] = "Bearer"
    return json_response({"error": error, "detail": detail}, status=status, headers=headers)


@web.middleware
async def errors_middleware(request: web.Request, handler) -> web.StreamResponse:
    """Every failure becomes a JSON error with the right status; counted by outcome."""
    metrics = request.app[METRICS]
    try:
        response = await handler(request)
    except RequestError as exc:
        metrics.outcome(request.path, exc.error)
        return _json_error(exc.status, exc.error, exc.detail, exc.headers)
    except web.HTTPException as exc:  # aiohttp's own: 404, 405, 413 from client_max_size
        metrics.outcome(request.path, f"http_{exc.status}")
        # Keep the headers HTTP requires of the status (Allow on a 405, RFC 9110 15.5.6).
        keep = {k: v for k, v in exc.headers.items() if k.lower() == "allow"}
        error = exc.reason.lower().replace(" ", "_")
        return _json_error(exc.status, error, exc.text or "", keep)
    except asyncio.CancelledError:
        # aiohttp cancels the handler when the client disconnects (transport gone), and
        # on shutdown (transport still there: not the client's doing, not counted).
        if request.transport is None:
            _client_gone(request)
        raise
    except ConnectionError:  # the upload broke off: the client's doing, not the edge's
        _client_gone(request)
        return _json_error(400, "client_disconnected", "the connection was lost")
    except Exception:
        log.exception("internal error on %s", request.path)
        metrics.outcome(request.path, "internal_error")
        return _json_error(500, "internal_error", "the edge failed on this request")
    metrics.outcome(request.path, "ok")
    return response


def _client_gone(request: web.Request) -> None:
    """One line, no traceback: a dropped upload is routine on a radio link."""
    request.app[METRICS].outcome(request.path, "client_disconnected")
    log.info("client %s went away during %s", request.remote, request.path)


def _check_auth(request: web.Request, token: str) -> None:
    if token:
        header = request.headers.get("Authorization", "")
        scheme, _, given = header.partition(" ")
        # aiohttp decodes header bytes as UTF-8 with surrogateescape; encoding back the
        # same way gives the bytes as sent, so a non-UTF-8 token is just a wrong one.
        sent = given.encode("utf-8", "surrogateescape")
        if scheme.lower() != "bearer" or not hmac.compare_digest(sent, token.encode()):
            raise RequestError(401, "unauthorized", "missing or wrong bearer token")
    if request.transport is not None:
        request.app[TRUSTED].add(request.transport)


def _deadline(request: web.Request) -> float | None:
    """The companion's deadline on the loop's clock, or None when it sent none."""
    values = request.headers.getall(DEADLINE_HEADER, [])
    if not values:
        return None
    try:
        if len(values) > 1:
            raise ValueError
        ms = float(values[0])
    except ValueError:
        raise RequestError(400, "bad_header", f"{DEADLINE_HEADER} must be one number") from None
    if not 0.0 <= ms <= MAX_DEADLINE_MS:  # also refuses NaN and ±inf
        raise RequestError(
            400, "bad_header", f"{DEADLINE_HEADER} must be in [0, {MAX_DEADLINE_MS:g}] ms"
        )
    return asyncio.get_running_loop().time() + ms / 1e3


def _left_s(deadline: float | None, cap_s: float) -> float:
    """Seconds to wait: ``cap_s``, less if the deadline comes sooner; 503 if it is past."""
    if deadline is None:
        return cap_s
    left = deadline - asyncio.get_running_loop().time()
    if left <= 0:
        raise RequestError(503, "deadline_passed", "the companion's deadline has passed")
    return min(cap_s, left)


def _parse_query(request: web.Request) -> tuple[str, float, bool, tuple[float, float] | None]:
    q = request.query
    unknown = sorted(set(q) - ALLOWED_FIELDS)
    if unknown:
        raise RequestError(
            400, "unknown_field", f"unknown fields {unknown}; allowed {sorted(ALLOWED_FIELDS)}"
        )
    # A repeated field is ambiguous (which one wins differs between proxies and servers).
    repeated = sorted(k for k in set(q) if len(q.getall(k)) > 1)
    if repeated:
        raise RequestError(400, "repeated_field", f"fields given more than once: {repeated}")
    drone = q.get("drone", "")
    if not DRONE_ID.match(drone):
        raise RequestError(400, "bad_field", "drone must be 1-64 characters of [A-Za-z0-9_.:-]")

    def number(name: str) -> float:
        lo, hi, unit = RANGES[name]
        try:
            value = float(q[name])
        except (KeyError, ValueError):
            raise RequestError(400, "bad_field", f"{name} must be a number") from None
        if not lo <= value <= hi:  # also refuses NaN and ±inf
            raise RequestError(400, "bad_field", f"{name} must be in [{lo:g}, {hi:g}] {unit}")
        return value

    t = number("t")
    depth = q.get("depth", "0")
    if depth not in DEPTH_VALUES:
        raise RequestError(400, "bad_field", "depth must be 0 or 1")
    prev = None
    if ("v" in q) != ("theta" in q):
        raise RequestError(400, "bad_field", "send v and theta together, or neither")
    if "v" in q:
        prev = (number("v"), number("theta"))
    return drone, t, depth in ("1", "true"), prev


async def navigate(request: web.Request) -> web.Response:
    t_start = time.perf_counter()
    settings, state, metrics = request.app[SETTINGS], request.app[STATE], request.app[METRICS]
    _check_auth(request, settings.token)
    drone, t_frame, want_depth, prev = _parse_query(request)
    if request.content_type != "image/jpeg":
        raise RequestError(415, "unsupported_media_type", "send the frame as image/jpeg")
    if state.batcher is None or state.navigator is None:
        raise RequestError(503, "not_ready", "models are still loading")
    if not state.batcher.healthy:
        raise RequestError(503, "not_ready", "the micro-batcher has died; restart the edge")
    if want_depth and state.navigator.depth is None:
        raise RequestError(422, "no_depth_model", "this edge runs no depth model")
    deadline = _deadline(request)
    if state.batcher.full:  # at once, before the upload is read
        raise RequestError(503, "overloaded", "the edge's queue is full", RETRY_AFTER)
    try:
        # client_max_size bounds the size (413); this, the time a slow sender may take.
        async with asyncio.timeout(_left_s(deadline, settings.body_timeout_s)):
            body = await request.read()
    except TimeoutError:
        _left_s(deadline, math.inf)  # the deadline's 503 when that is what ran out
        raise RequestError(408, "body_timeout", "the body did not arrive in time") from None
    t0 = time.perf_counter()
    try:
        # Header, size limits and EOI here; the decode itself runs in the batch thread.
        header = check_jpeg(body, settings.max_width_px, settings.max_height_px,
                            settings.min_side_px)  # fmt: skip
    except ImageError as exc:
        raise RequestError(400, "bad_image", str(exc)) from None
    t_check = (time.perf_counter() - t0) * 1e3
    if want_depth and header[2] != 3:
        raise RequestError(422, "depth_needs_rgb", "depth needs an RGB frame; this one is gray")
    job = NavJob(drone, t_frame, body, header, want_depth, ControlState(*prev) if prev else None)
    t1 = time.perf_counter()
    with metrics.in_flight.track_inprogress():
        try:
            async with asyncio.timeout(_left_s(deadline, settings.request_timeout_s)):
                result: NavResult | Refused = await state.batcher.submit(job, deadline)
        except BatcherDead:
            raise RequestError(503, "not_ready", "the micro-batcher has died") from None
        except QueueFull as exc:
            raise RequestError(503, "overloaded", str(exc), RETRY_AFTER) from None
        except TimeoutError:  # DeadlinePassed too
            _left_s(deadline, math.inf)
            raise RequestError(503, "overloaded", "no result within request_timeout_s") from None
    if isinstance(result, Refused):
        raise RequestError(400, "bad_image", result.detail)
    t_batch = (time.perf_counter() - t1) * 1e3
    timings = dict(result.timings_ms)
    timings["decode"] += t_check
    busy = timings["decode"] - t_check + timings["nav"] + timings["depth"] + timings["degage"]
    timings["queue"] = max(0.0, t_batch - busy)
    timings["total"] = (time.perf_counter() - t_start) * 1e3
    metrics.observe_stages(timings)
    occupancy = None
    if result.occupancy is not None:
        # One vectorised rounding instead of W round() calls on the event loop.
        occupancy = np.round(np.asarray(result.occupancy, np.float64), 4).tolist()
    return json_response({
        "drone": drone, "t": t_frame, "s": result.s, "p": result.p, "occupancy": occupancy,
        "command": result.command, "timings_ms": {k: round(v, 3) for k, v in timings.items()},
        "batch_size": result.batch_size,
        "depth_model": state.depth_description if want_depth else None,
    })  # fmt: skip


async def healthz(request: web.Request) -> web.Response:
    """Liveness: 200 while the process can serve (or is still loading); 503 once the
    micro-batcher has died, which only a restart mends."""
    batcher = request.app[STATE].batcher
    if batcher is not None and batcher.death is not None:
        return json_response({"status": "batcher_dead"}, status=503)
    return json_response({"status": "ok"})


async def readyz(request: web.Request) -> web.Response:
    """Readiness: models loaded and the micro-batcher's collector alive."""
    state = request.app[STATE]
    ready = state.batcher is not None and state.batcher.healthy
    body = {"ready": ready, "depth_model": state.depth_description}
    if state.batcher is not None and state.batcher.death is not None:
        body["reason"] = "micro-batcher died"
    return json_response(body, status=200 if ready else 503)


async def metrics_handler(request: web.Request) -> web.Response:
    body, content_type = request.app[METRICS].render()
    return web.Response(body=body, headers={"Content-Type": content_type})


async def openapi_handler(request: web.Request) -> web.Response:
    return json_response(request.app[OPENAPI])


def load_navigator(settings: EdgeSettings) -> EdgeNavigator:
    """Load NavNet and the depth backend (blocking; run it in a thread)."""
    import torch

    from edge.depth.registry import make_backend
    from navcore.caa import CaaParams, ControlParams
    from navcore.degage import DegageParams
    from navcore.navnet import default_weights, load_navnet
    from navcore.steer import check_mode

    torch.set_num_threads(settings.torch_threads)
    navnet, _ = load_navnet(settings.navnet_weights or default_weights("gray"), in_channels=1)
    spec = settings.depth_backend
    depth: DepthBackend | None = None
    if spec and spec != "none":
        if spec.startswith(("hf:", "onnx:")):
            from edge.depth import hf_backend, onnx_backend

            path, size = spec.split(":", 1)[1], settings.depth_input_size
            if spec.startswith("hf:"):  # torch: the set_num_threads above
                depth = hf_backend.HFDepthBackend(path, input_size=size)
            else:
                depth = onnx_backend.OnnxDepthBackend(
                    path, input_size=size, threads=settings.torch_threads
                )
        else:
            # ONNX Runtime's default pool would take every core, spinning between frames.
            depth = make_backend(spec, threads=settings.torch_threads)
        if depth.needs_truth:
            raise ValueError("the ground-truth backend is simulator-only; the edge cannot run it")
    control = ControlParams(v_max_m_s=settings.v_max_m_s, alpha=settings.alpha, beta=settings.beta)
    return EdgeNavigator(
        navnet, depth, control,
        CaaParams(settings.drone_width_cols, settings.t_low, settings.t_high),
        DegageParams(d_low_m=settings.d_low_m, d_high_m=settings.d_high_m),
        ttl_s=settings.drone_state_ttl_s, max_drones=settings.max_drones,
        caa_mode=check_mode(settings.caa),
    )  # fmt: skip


def create_app(settings: EdgeSettings, navigator: EdgeNavigator | None = None) -> web.Application:
    """The aiohttp application. ``navigator`` skips model loading (tests, bench)."""
    app = web.Application(client_max_size=settings.max_body_bytes, middlewares=[errors_middleware])
    app[SETTINGS] = settings
    app[METRICS] = EdgeMetrics()
    app[STATE] = ServiceState()
    app[TRUSTED] = weakref.WeakSet()

    @contextlib.asynccontextmanager
    async def models(app: web.Application) -> AsyncIterator[None]:
        state = app[STATE]
        nav = navigator
        if nav is None:
            log.info("loading models (depth backend %r)", settings.depth_backend)
            nav = await asyncio.wait_for(
                asyncio.to_thread(load_navigator, settings), timeout=settings.load_timeout_s
            )
        batcher = MicroBatcher(nav.run_batch, settings.max_batch, settings.batch_wait_ms / 1e3,
                               on_batch=app[METRICS].observe_batch,
                               max_queue=settings.max_queue)  # fmt: skip
        await batcher.start()
        state.navigator, state.batcher = nav, batcher
        state.depth_description = nav.depth.description if nav.depth is not None else None
        log.info("edge ready: depth %s", state.depth_description)
        try:
            yield
        finally:
            state.batcher = None
            await batcher.close()

    app.cleanup_ctx.append(models)
    app.router.add_post("/v1/navigate", navigate)
    app.router.add_get("/healthz", healthz)
    app.router.add_get("/readyz", readyz)
    app.router.add_get("/metrics", metrics_handler)
    app.router.add_get("/openapi.json", openapi_handler)
    from edge.openapi import openapi_document

    app[OPENAPI] = openapi_document()
    return app
