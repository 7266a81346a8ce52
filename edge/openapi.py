"""The edge's HTTP interface as OpenAPI 3 data, served at ``GET /openapi.json``.

Written by hand as data (not generated from the handlers), but from the same constants
the handlers check — the query fields, their ranges, the drone-id pattern, the depth flag
values — so the two cannot drift on those; ``tests/test_edge_openapi.py`` checks that the
routes match the application's router and fuzzes the live service against this document.
"""

from __future__ import annotations

from typing import Any

from edge.query import DEPTH_VALUES, DRONE_ID_PATTERN, RANGES

_NUMBER = {"type": "number"}
_ERROR_REF = {"$ref": "#/components/schemas/Error"}


def _error(description: str) -> dict[str, Any]:
    return {"description": description, "content": {"application/json": {"schema": _ERROR_REF}}}


def _json(description: str, schema: dict[str, Any]) -> dict[str, Any]:
    return {"description": description, "content": {"application/json": {"schema": schema}}}


def _range(name: str, description: str, required: bool) -> dict[str, Any]:
    lo, hi, unit = RANGES[name]
    return {
        "name": name, "in": "query", "required": required,
        "description": f"{description} ({unit}, {lo:g} to {hi:g})",
        "schema": {"type": "number", "minimum": lo, "maximum": hi},
    }  # fmt: skip


def openapi_document(version: str = "1") -> dict[str, Any]:
    """The OpenAPI 3.0 description of every route of :func:`edge.service.create_app`."""
    navigate = {
        "summary": "NavNet (s, p) for one frame, with depth → DEGAGE → CAA when asked",
        "operationId": "navigate",
        # The deadline header is described, not declared: a fuzzer's tiny deadlines would
        # earn the 503s they ask for.
        "description": "The companion may send Codrone-Deadline-Ms, the milliseconds it "
                       "still waits (0 to 60000): past it the request is dropped unrun "
                       "(503 deadline_passed).",
        "security": [{"bearer": []}],
        "parameters": [
            {"name": "drone", "in": "query", "required": True, "description": "drone id",
             "schema": {"type": "string", "pattern": DRONE_ID_PATTERN, "minLength": 1,
                        "maxLength": 64}},
            _range("t", "the frame's capture time, time.time() on the drone", True),
            {"name": "depth", "in": "query", "required": False,
             "description": "run the depth model too (needs an RGB frame); default 0",
             "schema": {"type": "string", "enum": list(DEPTH_VALUES)}},
            _range("v", "the drone's filtered speed v_{t-1}; send with theta", False),
            _range("theta", "the drone's filtered steering angle θ_{t-1}; send with v", False),
        ],
        "requestBody": {
            "required": True,
            "description": "one JPEG frame: grayscale for navigation, RGB for depth",
            "content": {"image/jpeg": {"schema": {"type": "string", "format": "binary"}}},
        },
        "responses": {
            "200": _json("the decision", {"$ref": "#/components/schemas/NavReply"}),
            "400": _error("bad_image, bad_field, bad_header, unknown_field or repeated_field"),
            "401": _error("missing or wrong bearer token"),
            "408": _error("body_timeout: the body did not arrive within body_timeout_s"),
            "413": _error("body over max_body_bytes"),
            "415": _error("not image/jpeg"),
            "422": _error("depth asked of a gray frame, or of an edge without a depth model"),
            "503": _error("not_ready (models loading, micro-batcher dead), overloaded (a full "
                          "queue: with Retry-After) or deadline_passed"),
        },
    }  # fmt: skip
    ready = {
        "type": "object", "required": ["ready", "depth_model"],
        "properties": {"ready": {"type": "boolean"},
                       "depth_model": {"type": "string", "nullable": True},
                       "reason": {"type": "string"}},
    }  # fmt: skip
    health = {"type": "object", "required": ["status"],
              "properties": {"status": {"type": "string"}}}  # fmt: skip
    return {
        "openapi": "3.0.3",
        "info": {"title": "CoDrone edge navigation service", "version": version,
                 "description": "NavNet, depth, DEGAGE and CAA for a fleet of drones "
                                "(docs/edge.md). Every error is a JSON {error, detail}."},
        "paths": {
            "/v1/navigate": {"post": navigate},
            "/healthz": {"get": {"summary": "liveness (503 once the micro-batcher has died)",
                                 "operationId": "healthz",
                                 "responses": {"200": _json("alive", health),
                                               "503": _json("needs a restart", health)}}},
            "/readyz": {"get": {"summary": "readiness: models loaded, micro-batcher alive",
                                "operationId": "readyz",
                                "responses": {"200": _json("ready", ready),
                                              "503": _json("not ready", ready)}}},
            "/metrics": {"get": {"summary": "Prometheus metrics", "operationId": "metrics",
                                 "responses": {"200": {"description": "Prometheus text format",
                                                       "content": {"text/plain": {
                                                           "schema": {"type": "string"}}}}}}},
            "/openapi.json": {"get": {"summary": "this document", "operationId": "openapi",
                                      "responses": {"200": _json("OpenAPI 3.0",
                                                                 {"type": "object"})}}},
        },
        "components": {
            "securitySchemes": {"bearer": {"type": "http", "scheme": "bearer"}},
            "schemas": {"Error": _ERROR_SCHEMA, "NavReply": _NAV_REPLY},
        },
    }  # fmt: skip


_ERROR_SCHEMA = {
    "type": "object", "required": ["error", "detail"],
    "properties": {"error": {"type": "string"}, "detail": {"type": "string"}},
}  # fmt: skip

_NAV_REPLY = {
    "type": "object",
    "required": ["drone", "t", "s", "p", "occupancy", "command", "timings_ms", "batch_size",
                 "depth_model"],
    "properties": {
        "drone": {"type": "string"},
        "t": _NUMBER,
        "s": {"type": "number", "minimum": -1, "maximum": 1},
        "p": {"type": "number", "minimum": 0, "maximum": 1},
        "occupancy": {"type": "array", "nullable": True,
                      "items": {"type": "number", "minimum": 0, "maximum": 1}},
        "command": {
            "type": "object",
            "required": ["v_m_s", "theta_rad", "forward_m_s", "yaw_rate_rad_s", "window_risk"],
            "properties": {"v_m_s": _NUMBER, "theta_rad": _NUMBER, "forward_m_s": _NUMBER,
                           "yaw_rate_rad_s": _NUMBER,
                           "window_risk": {"type": "number", "nullable": True},
                           "caa_branch": {"type": "string",
                                          "enum": ["follow", "gap", "slow", "closing", "stop"]}},
        },
        "timings_ms": {
            "type": "object",
            "required": ["decode", "queue", "nav", "depth", "degage", "total"],
            "additionalProperties": _NUMBER,
        },
        "batch_size": {"type": "integer", "minimum": 1},
        "depth_model": {"type": "string", "nullable": True},
    },
}  # fmt: skip
