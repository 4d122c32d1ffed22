"""The operator's commands as Foxglove WebSocket services of the live view (server.py): one
service per command, /formation/<command>, whose request and response are JSON objects. Foxglove's
Service Call panel sends the JSON it is given ({"vehicles": "all"}); the service sets its
"command" and hands it to the station, whose reply is the response.

foxglove-sdk (0.30) runs each call's handler on a thread of its blocking pool (tokio's
spawn_blocking), so a handler may wait for the station's answer (up to ~10 s) while the server
goes on serving the channels and other calls; it refuses a client's 33rd call in flight ("Too
many requests"). A handler that raised would be answered with a Service Call Failure, which
Foxglove's panel need not show: every call gets a JSON reply instead."""

from __future__ import annotations

import json
import logging
from collections.abc import Callable, Iterable

import foxglove
from foxglove.websocket import MessageSchema, Service, ServiceRequest, ServiceSchema

from gcs.control.requests import error_reply
from gcs.recording import schemas
from gcs.recording.channels import encode
from gcs.recording.metadata import jsonable

Call = Callable[[dict, str], dict]
"""The station's: a request and who sent it, to the station's reply (waiting for it)."""
PREFIX = "/formation/"
ENCODING = "json"
logger = logging.getLogger(__name__)

# Foxglove reads a JSON schema into its own types and refuses a service whose schema has a
# property of no single type (a union, anyOf): "vehicles", a name or a list, is described, not
# typed, and "results" is typed only as an object.
REQUEST = {
    "description": 'An operator command, the service\'s. "vehicles": "all", a group\'s name or a '
    'list of vehicle ids; and the command\'s own fields (convert\'s "shape" and "mode", ...). '
    'Its "command" is set to the service\'s.',
    "type": "object",
    "properties": {},
    "additionalProperties": True,
}
RESPONSE = {
    "description": "The station's reply, once it has answered.",
    "type": "object",
    "properties": {
        "command": {"type": "string"},
        "ok": {"type": "boolean"},
        "error": {"type": "string", "description": "why the request is refused (only then)"},
        "results": {
            "type": "object",
            "description": "each vehicle's answer, by vehicle id",
            "properties": {},
            "additionalProperties": {
                "type": "object",
                "properties": {
                    "result": {"type": "string", "enum": ["accepted", "refused", "timed out"]},
                    "reason": {"type": "string", "description": "why, if not accepted"},
                },
            },
        },
    },
    "additionalProperties": True,
}


def service_name(command: str) -> str:
    """The service of a command."""
    return PREFIX + command


def command_services(call: Call, commands: Iterable[str]) -> list[Service]:
    """A JSON service per command, answered by call."""
    return [
        Service(service_name(command), schema=_schema(command), handler=_handler(call, command))
        for command in commands
    ]


def _schema(command: str) -> ServiceSchema:
    return ServiceSchema(
        f"formation.{command}",
        request=_message_schema(f"formation.{command}.Request", REQUEST),
        response=_message_schema(f"formation.{command}.Response", RESPONSE),
    )


def _message_schema(name: str, schema: dict) -> MessageSchema:
    return MessageSchema(
        encoding=ENCODING,
        schema=foxglove.Schema(name=name, encoding="jsonschema", data=schemas.encode(schema)),
    )


def _handler(call: Call, command: str) -> Callable[[ServiceRequest], bytes]:
    """A service's handler: the reply to a request, an error reply if call fails."""

    def handle(request: ServiceRequest) -> bytes:
        sender = f"foxglove client {request.client_id}"
        try:
            return encode(jsonable(_reply(call, command, request.payload, sender)))
        except Exception as exc:
            logger.exception("the station failed to answer %s from %s", command, sender)
            return encode(error_reply(f"the station failed: {type(exc).__name__}: {exc}"))

    return handle


def _reply(call: Call, command: str, payload: bytes, sender: str) -> object:
    """call's reply to the request, or an error reply if the payload is not a JSON object."""
    try:
        request = json.loads(payload)
    except ValueError as exc:  # UnicodeDecodeError too
        return error_reply(f"the request is not JSON: {exc}")
    if not isinstance(request, dict):
        return error_reply(f"the request must be a JSON object, not {json.dumps(request)[:40]}")
    request["command"] = command
    return call(request, sender)
