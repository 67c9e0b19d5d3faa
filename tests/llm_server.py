"""A real loopback HTTP server speaking OpenAI's wire formats, with scripted faults (test helper).

It answers ``POST /v1/responses`` (Responses API) and ``POST /v1/chat/completions`` (Chat Completions) the
way OpenAI or vLLM would, so tests drive the real ``openai`` SDK backends over real sockets. Each request
gets one fault from a :class:`FaultPlan` -- by robot id (read from the user message, which is the robot's
observation JSON) or in arrival order -- and the server counts what it injected, so a test can compare the
policy's fallback counts with the faults one for one:

``good``         a valid answer (``answer(observation)`` picks the action)
``slow``         a valid answer, but only after ``slow_seconds`` (longer than the client's timeout)
``http429``      HTTP 429 rate limit
``http500``      HTTP 500 server error
``malformed``    HTTP 200 whose answer text is not JSON
``not_allowed``  HTTP 200 with an action outside the event's whitelist
``drop``         the connection is closed without any response

The server stops itself after ``max_requests`` requests or ``max_seconds`` seconds, whichever comes first,
so a test that goes wrong cannot hang on it (and ``max_requests`` kills it mid-run on purpose).

Every request body is first checked against the ``openai`` SDK's own request types (its TypedDicts, read
strictly: no unknown field, no wrong type), as OpenAI's API checks it; a body the API would refuse gets its
HTTP 400 ``invalid_request_error`` and is kept in ``rejected``.  Chat requests may also carry the
``json_object`` + ``schema`` extension of llama.cpp's and vLLM's servers (OpenAI-compatible servers take
it).  ``responses_example`` is a Responses API body to answer with instead of the server's own (its message
text replaced by the answer), so a test can serve the documented examples.

``refuse_formats`` maps a wire format (``json_schema``, ``json_object+schema``, ``json_object``, ``text``)
to the HTTP status a request in that format gets, as servers that do not take it answer (llama.cpp's
server: 500 for json_schema); ``echo_key`` makes error messages repeat the request's Authorization header,
as some proxies do.  :class:`NonLLMServer` is an HTTP server that is no LLM at all.
"""

from __future__ import annotations

import contextlib
import functools
import itertools
import json
import socket
import threading
from collections import Counter
from collections.abc import Callable, Iterable, Mapping
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any

FAULTS = ("good", "slow", "http429", "http500", "malformed", "not_allowed", "drop")

#: What each fault should become in the policy's metrics (None: the answer is used).
EXPECTED_REASON = {
    "good": None,
    "slow": "timeout",
    "http429": "transport",
    "http500": "transport",
    "drop": "transport",
    "malformed": "parse",
    "not_allowed": "not_allowed",
}


def default_answer(observation: Mapping[str, Any]) -> str:
    """A sensible deterministic action from the observation (so a 'good' run forages reasonably)."""
    if observation["event_type"] == "SEARCH_STARVATION_DECISION":
        return "RETURN_FOR_INFO" if observation.get("elapsed_search_sec", 0) > 90 else "CONTINUE_SEARCH"
    if observation.get("last_pickup_location") and observation["resource_density"] >= 2:
        return "USE_SITE_FIDELITY"
    return "FOLLOW_PHEROMONE" if observation["active_pheromone_count"] > 0 else "UNINFORMED_SEARCH"


def outside_whitelist(observation: Mapping[str, Any]) -> str:
    """A real action name that this event does not allow."""
    starving = observation["event_type"] == "SEARCH_STARVATION_DECISION"
    return "FOLLOW_PHEROMONE" if starving else "RETURN_FOR_INFO"


class FaultPlan:
    """Which fault each request gets: by robot id (a fault, or a list used in order), else the next one of
    ``sequence`` (arrival order), else ``default``."""

    def __init__(
        self,
        by_robot: Mapping[str, str | Iterable[str]] | None = None,
        sequence: Iterable[str] | None = None,
        default: str = "good",
    ) -> None:
        self._by_robot = {
            robot: [f] if isinstance(f, str) else list(f) for robot, f in (by_robot or {}).items()
        }
        self._sequence = list(sequence or [])
        self.default = default
        for fault in itertools.chain([default], self._sequence, *self._by_robot.values()):
            if fault not in FAULTS:
                raise ValueError(f"unknown fault {fault!r}; known: {FAULTS}")
        self._robot_position: Counter[str] = Counter()
        self._sequence_position = 0
        self._lock = threading.Lock()

    def next_fault(self, robot_id: str | None) -> str:
        with self._lock:
            faults = self._by_robot.get(robot_id or "", [])
            if self._robot_position[robot_id or ""] < len(faults):
                self._robot_position[robot_id or ""] += 1
                return faults[self._robot_position[robot_id or ""] - 1]
            if self._sequence_position < len(self._sequence):
                self._sequence_position += 1
                return self._sequence[self._sequence_position - 1]
            return self.default


class LoopbackLLMServer:
    """``with LoopbackLLMServer(plan) as server:`` then point an SDK at ``server.base_url``."""

    def __init__(
        self,
        plan: FaultPlan | None = None,
        answer: Callable[[Mapping[str, Any]], str] = default_answer,
        slow_seconds: float = 2.0,
        max_requests: int = 20_000,
        max_seconds: float = 120.0,
        model: str = "loopback-model",
        refuse_formats: Mapping[str, int] | None = None,
        echo_key: bool = False,
        responses_example: Mapping[str, Any] | None = None,
    ) -> None:
        self.plan = plan or FaultPlan()
        self.answer = answer
        self.slow_seconds = slow_seconds
        self.max_requests = max_requests
        self.max_seconds = max_seconds
        self.model = model
        self.refuse_formats = dict(refuse_formats or {})
        self.echo_key = echo_key
        self.responses_example = responses_example
        self.injected: Counter[str] = Counter()
        self.requests: list[dict[str, Any]] = []  # {"path", "body", "robot_id", "fault"}
        self.rejected: list[dict[str, Any]] = []  # {"path", "body", "errors"}: bodies the API would refuse
        self._lock = threading.Lock()
        self._stopping = threading.Event()
        self._httpd: ThreadingHTTPServer | None = None
        self._thread: threading.Thread | None = None
        self.base_url = ""
        self._watchdog: threading.Timer | None = None
        self._connections: set[socket.socket] = set()  # open keep-alive connections, cut when stopped

    # -- lifecycle -------------------------------------------------------------------------------------
    def start(self) -> LoopbackLLMServer:
        handler = type("Handler", (_Handler,), {"owner": self})
        self._httpd = _Server(("127.0.0.1", 0), handler)
        self._httpd.daemon_threads = True
        host, port = self._httpd.server_address[:2]
        self.base_url = f"http://{host}:{port}/v1"
        self._thread = threading.Thread(target=self._httpd.serve_forever, kwargs={"poll_interval": 0.05})
        self._thread.daemon = True
        self._thread.start()
        self._watchdog = threading.Timer(self.max_seconds, self.stop)
        self._watchdog.daemon = True
        self._watchdog.start()
        return self

    def stop(self) -> None:
        self._stopping.set()  # wakes every 'slow' handler
        if self._watchdog is not None:
            self._watchdog.cancel()
        with self._lock:
            httpd, self._httpd = self._httpd, None
        if httpd is not None:
            httpd.shutdown()  # never called from the serving thread: stop() runs in callers or timers
            httpd.server_close()
            # a stopped server is dead: pooled keep-alive connections are cut too, not served on
            with self._lock:
                connections, self._connections = list(self._connections), set()
            for connection in connections:
                with contextlib.suppress(OSError):
                    connection.shutdown(socket.SHUT_RDWR)
            if self._thread is not None:
                self._thread.join(timeout=5)

    def __enter__(self) -> LoopbackLLMServer:
        return self.start()

    def __exit__(self, *_exc: object) -> None:
        self.stop()

    # -- request handling (called from handler threads) -------------------------------------------------
    def admit(self, path: str, body: dict[str, Any]) -> tuple[str, dict[str, Any] | None]:
        observation = _observation_of(body)
        robot_id = observation.get("robot_id") if observation else None
        fault = self.plan.next_fault(robot_id)
        with self._lock:
            self.injected[fault] += 1
            self.requests.append({"path": path, "body": body, "robot_id": robot_id, "fault": fault})
            over = len(self.requests) >= self.max_requests
        if over:
            threading.Thread(target=self.stop, daemon=True).start()
        return fault, observation

    def answer_text(self, fault: str, observation: dict[str, Any] | None) -> str:
        if fault == "malformed":
            return "I think the robot should probably search near the nest."
        if observation is None:
            return "{}"
        action = outside_whitelist(observation) if fault == "not_allowed" else self.answer(observation)
        return json.dumps({"action": action, "rationale": f"scripted {fault} answer"})

    def received(self, robot_id: str) -> list[dict[str, Any]]:
        """The observations the server received from one robot, in arrival order."""
        return [_observation_of(r["body"]) for r in self.requests if r["robot_id"] == robot_id]


@functools.cache
def _request_type(path: str) -> Any:
    """The SDK's request type of an endpoint, read strictly (the API refuses unknown fields)."""
    from openai.types.chat.completion_create_params import CompletionCreateParamsNonStreaming
    from openai.types.responses.response_create_params import ResponseCreateParamsNonStreaming
    from pydantic import ConfigDict, TypeAdapter

    params = {
        "/v1/responses": ResponseCreateParamsNonStreaming,
        "/v1/chat/completions": CompletionCreateParamsNonStreaming,
    }[path]
    # a TypedDict takes no config of its own; inside a list it inherits the adapter's
    return TypeAdapter(list[params], config=ConfigDict(extra="forbid", strict=True))


def request_errors(path: str, body: Mapping[str, Any]) -> list[dict[str, Any]]:
    """What OpenAI's API would refuse in ``body`` (by the SDK's request types): ``[]`` for a good body,
    else errors shaped as the API's (``message``, ``param``, ``code``)."""
    from pydantic import ValidationError

    if path not in ("/v1/responses", "/v1/chat/completions"):
        return []
    checked = dict(body)
    response_format = checked.get("response_format")
    if isinstance(response_format, dict) and response_format.get("type") == "json_object":
        # llama.cpp's and vLLM's json_object + schema: an extension of OpenAI-compatible servers
        checked["response_format"] = {k: v for k, v in response_format.items() if k != "schema"}
    if "model" not in checked:
        return [{"message": "Missing required parameter: 'model'.", "param": "model", "code": "missing"}]
    try:
        _request_type(path).validate_python([checked])
    except ValidationError as error:
        out = []
        for problem in error.errors():
            param = ".".join(str(part) for part in problem["loc"][1:])
            if problem["type"] == "extra_forbidden":
                message, code = f"Unknown parameter: '{param}'.", "unknown_parameter"
            else:
                message, code = f"Invalid value for '{param}': {problem['msg']}.", "invalid_value"
            out.append({"message": message, "param": param, "code": code})
        return out
    return []


def wire_format(body: Mapping[str, Any]) -> str:
    """Which structured-output mode a chat request asks for (the names of llm.openai_chat.WIRE_FORMATS)."""
    response_format = body.get("response_format")
    if not response_format:
        return "text"
    if response_format.get("type") == "json_object" and "schema" in response_format:
        return "json_object+schema"
    return str(response_format.get("type"))


class NonLLMServer:
    """An HTTP server that is no LLM: ``kind="html"`` answers every request with a 200 HTML page,
    ``kind="404"`` with HTTP 404 (a web server, a wrong base URL)."""

    def __init__(self, kind: str = "html") -> None:
        if kind not in ("html", "404"):
            raise ValueError(f"kind must be 'html' or '404', not {kind!r}")
        self.kind = kind
        self.hits = 0
        self.base_url = ""
        self._httpd: ThreadingHTTPServer | None = None

    def __enter__(self) -> NonLLMServer:
        owner = self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, *_args: Any) -> None:
                pass

            def do_GET(self) -> None:
                owner.hits += 1
                self.rfile.read(int(self.headers.get("Content-Length", 0)))
                page = b"<html><body><h1>It works!</h1></body></html>"
                self.send_response(200 if owner.kind == "html" else 404)
                self.send_header("Content-Type", "text/html")
                self.send_header("Content-Length", str(len(page)))
                self.end_headers()
                self.wfile.write(page)

            do_POST = do_GET

        self._httpd = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self._httpd.daemon_threads = True
        host, port = self._httpd.server_address[:2]
        self.base_url = f"http://{host}:{port}/v1"
        serve = threading.Thread(target=self._httpd.serve_forever, args=(0.05,), daemon=True)
        serve.start()
        return self

    def __exit__(self, *_exc: object) -> None:
        if self._httpd is not None:
            self._httpd.shutdown()
            self._httpd.server_close()


#: An experiment file with one small cell, GA-CPFA and an LLM policy asking ``{url}`` (``.format(url=...)``).
LLM_EXPERIMENT = """
[experiment]
name = "endpoint"
trials = 1
duration = 60.0

[grid]
robots = [4]
arenas = [6.0]
distributions = ["random"]

[[policies]]
name = "GA-CPFA"
kind = "cpfa"

[[policies]]
name = "LLM"
kind = "llm"
backend = "openai-compatible"
model = "m"
base_url = "{url}"
"""


def closed_port_url() -> str:
    """The base URL of a loopback port nothing listens on (bound, then released)."""
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    return f"http://127.0.0.1:{port}/v1"


def _user_text(body: Mapping[str, Any]) -> str | None:
    messages = body.get("input") if "input" in body else body.get("messages")
    if isinstance(messages, str):
        return messages
    for message in messages or []:
        if message.get("role") == "user":
            content = message.get("content")
            if isinstance(content, list):  # Responses API content parts
                return "".join(part.get("text", "") for part in content)
            return content
    return None


def _observation_of(body: Mapping[str, Any]) -> dict[str, Any] | None:
    text = _user_text(body)
    try:
        return json.loads(text) if text else None
    except json.JSONDecodeError:
        return None


def _tokens(text: str) -> int:
    """A deterministic stand-in for a tokenizer: one token per four characters."""
    return max(1, len(text) // 4)


class _Server(ThreadingHTTPServer):
    # 64 robots connect at once; the default listen backlog of 5 drops SYNs, which the kernel retries only
    # after 1 s -- a "timeout" the robots' models never caused.
    request_queue_size = 1024


class _Handler(BaseHTTPRequestHandler):
    owner: LoopbackLLMServer
    protocol_version = "HTTP/1.1"  # keep-alive, as real servers: the SDK reuses connections

    def log_message(self, *_args: Any) -> None:  # quiet
        pass

    def setup(self) -> None:
        super().setup()
        with self.owner._lock:
            self.owner._connections.add(self.connection)

    def finish(self) -> None:
        with self.owner._lock:
            self.owner._connections.discard(self.connection)
        with contextlib.suppress(OSError):
            super().finish()

    def do_POST(self) -> None:
        if self.owner._stopping.is_set():  # stopped: no answer, as from a killed process
            self.close_connection = True
            return
        length = int(self.headers.get("Content-Length", 0))
        try:
            body = json.loads(self.rfile.read(length) or b"{}")
        except json.JSONDecodeError:
            self._send(
                400, {"error": {"message": "request body is not JSON", "type": "invalid_request_error"}}
            )
            return
        if self.path not in ("/v1/responses", "/v1/chat/completions"):
            self._send(404, {"error": {"message": f"no route {self.path}", "type": "invalid_request_error"}})
            return
        owner = self.owner
        errors = request_errors(self.path, body)
        if errors:
            with owner._lock:
                owner.rejected.append({"path": self.path, "body": body, "errors": errors})
            self._send(400, {"error": {**errors[0], "type": "invalid_request_error"}})
            return
        refused = owner.refuse_formats.get(wire_format(body))
        if refused is not None:
            message = f"response_format {wire_format(body)} is not supported"
            self._send(refused, {"error": {"message": message, "type": "invalid_request_error"}})
            return
        fault, observation = owner.admit(self.path, body)
        if fault == "drop":
            self.close_connection = True
            with contextlib.suppress(OSError):
                self.connection.shutdown(socket.SHUT_RDWR)
            return
        if fault == "http429":
            self._send(429, {"error": {"message": "rate limit reached", "type": "rate_limit_error"}})
            return
        if fault == "http500":
            message = "internal error"
            if owner.echo_key:
                message += f" (request had Authorization: {self.headers.get('Authorization')})"
            self._send(500, {"error": {"message": message, "type": "server_error"}})
            return
        if fault == "slow" and owner._stopping.wait(owner.slow_seconds):
            return
        text = owner.answer_text(fault, observation)
        prompt_tokens = _tokens(json.dumps(body.get("input") or body.get("messages")))
        if self.path == "/v1/responses" and owner.responses_example is not None:
            payload = _with_answer(owner.responses_example, text)
        elif self.path == "/v1/responses":
            payload = _responses_payload(body, text, prompt_tokens, owner.model)
        else:
            payload = _chat_payload(body, text, prompt_tokens, owner.model)
        self._send(200, payload)

    def _send(self, status: int, payload: dict[str, Any]) -> None:
        data = json.dumps(payload).encode()
        try:
            self.send_response(status)
            self.send_header("Content-Type", "application/json")
            self.send_header("Content-Length", str(len(data)))
            self.end_headers()
            self.wfile.write(data)
        except OSError:  # the client gave up (timeout) and closed the socket
            self.close_connection = True


def _responses_payload(body: Mapping[str, Any], text: str, prompt_tokens: int, model: str) -> dict[str, Any]:
    output_tokens = _tokens(text)
    return {
        "id": "resp_loopback",
        "object": "response",
        "created_at": 0,
        "status": "completed",
        "model": body.get("model", model),
        "output": [
            {
                "type": "message",
                "id": "msg_loopback",
                "status": "completed",
                "role": "assistant",
                "content": [{"type": "output_text", "text": text, "annotations": []}],
            }
        ],
        "parallel_tool_calls": True,
        "tool_choice": "auto",
        "tools": [],
        "usage": {
            "input_tokens": prompt_tokens,
            # every field the SDK's ResponseUsage requires (cache_write_tokens included)
            "input_tokens_details": {"cached_tokens": 0, "cache_write_tokens": 0},
            "output_tokens": output_tokens,
            "output_tokens_details": {"reasoning_tokens": 0},
            "total_tokens": prompt_tokens + output_tokens,
        },
    }


def _with_answer(example: Mapping[str, Any], text: str) -> dict[str, Any]:
    """``example`` with the text of its message's output_text part replaced by ``text``."""
    payload = json.loads(json.dumps(example))
    for item in payload["output"]:
        parts = (item.get("content") or []) if item["type"] == "message" else []
        for part in parts:
            if part["type"] == "output_text":
                part["text"] = text
    return payload


def _chat_payload(body: Mapping[str, Any], text: str, prompt_tokens: int, model: str) -> dict[str, Any]:
    completion_tokens = _tokens(text)
    return {
        "id": "chatcmpl-loopback",
        "object": "chat.completion",
        "created": 0,
        "model": body.get("model", model),
        "choices": [{"index": 0, "message": {"role": "assistant", "content": text}, "finish_reason": "stop"}],
        "usage": {
            "prompt_tokens": prompt_tokens,
            "completion_tokens": completion_tokens,
            "total_tokens": prompt_tokens + completion_tokens,
        },
    }
