"""A scripted OpenAI-compatible Chat Completions server on 127.0.0.1, for tests, dry runs and costs.

A *script* maps each request (:class:`FakeRequest`: the body, which turn, which pedestrian; the
route, ``/chat/completions`` or ``/completions``) to a :class:`FakeResponse` (a reply text and its
``finish_reason``, further choices for ``n`` > 1, or a status, headers, a delay, a raw body, a
dropped connection). ``GET /v1/models`` lists ``models`` (404 when None: a server without
the listing). The server counts requests and tokens; it refuses to serve more than
``max_requests`` (503: a client looping forever cannot hang a test) and can die after a number of
requests (``die_after``: the listening socket closes, as a crashed server's does).

Tokens are counted with a stated rule close to OpenAI's ``cl100k``/``o200k`` tokenizers on this
kind of text (:func:`count_tokens`): every word, every run of at most 3 digits and every other
non-space character is a token, each taking at most one space before it; a request adds 3 tokens per
message and 3 for the reply's priming (OpenAI's accounting of chat messages).

>>> count_tokens("(13.64, 5.80)")
9
>>> with FakeChatServer() as server:
...     server.url.startswith("http://127.0.0.1:")
True
"""

from __future__ import annotations

import json
import re
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import numpy as np

from trajprep.zero.protocol import HINTS, PRED_LEN, SAMPLES_PER_TURN, point_text

_TOKEN = re.compile(r" ?[A-Za-z]+| ?[0-9]{1,3}| ?[^\sA-Za-z0-9]|\s+")
_POINT = re.compile(r"\((-?[0-9]+(?:\.[0-9]+)?), (-?[0-9]+(?:\.[0-9]+)?)\)")
TOKENS_PER_MESSAGE = 3
TOKENS_PER_REPLY = 3
MAX_BODY_BYTES = 8 << 20


def count_tokens(text: str) -> int:
    """Tokens of ``text`` by the rule in the module docstring."""
    return len(_TOKEN.findall(text))


def prompt_tokens(messages: list[dict]) -> int:
    return sum(TOKENS_PER_MESSAGE + count_tokens(str(m.get("content", ""))) for m in messages) + TOKENS_PER_REPLY


@dataclass(frozen=True)
class FakeRequest:
    """One request as the script sees it."""

    index: int                      # arrival order, from 0
    body: dict
    authorization: str | None
    route: str = "chat"             # "chat": /chat/completions; "completions": /completions (a prompt text)

    @property
    def prompt(self) -> str:
        """The prompt text of a completions request."""
        return str(self.body.get("prompt") or "")

    @property
    def n(self) -> int:
        """The choices asked for (``n``, default 1)."""
        n = self.body.get("n", 1)
        return n if isinstance(n, int) and not isinstance(n, bool) and n > 0 else 1

    @property
    def messages(self) -> list[dict]:
        return list(self.body.get("messages") or [])

    @property
    def temperature(self) -> float | None:
        return self.body.get("temperature")

    @property
    def turn(self) -> int:
        """1-4: the user messages in the request."""
        return sum(1 for m in self.messages if m.get("role") == "user")

    @property
    def first_user(self) -> str:
        return next((str(m.get("content", "")) for m in self.messages if m.get("role") == "user"), "")

    @property
    def hints(self) -> int:
        """How many of the turn-1 hints the first user message carries."""
        return sum(1 for _, hint in HINTS if hint in self.first_user)

    @property
    def coords(self) -> str:
        """The observed points' text (``[(x, y), ...]``): which pedestrian the conversation is about."""
        return next((ln for ln in self.first_user.split("\n") if ln.startswith("[(")), "")

    @property
    def obs(self) -> np.ndarray:
        """The observed points as the prompt gives them (2 decimals)."""
        return np.array([[float(a), float(b)] for a, b in _POINT.findall(self.coords)], dtype=np.float64).reshape(-1, 2)


@dataclass(frozen=True)
class FakeResponse:
    """What the server answers: ``content`` as a chat completion, unless a raw ``body`` or ``drop``."""

    content: str | None = ""
    status: int = 200
    headers: tuple[tuple[str, str], ...] = ()
    delay_s: float = 0.0
    body: bytes | None = None
    drop: bool = False              # close the connection without a response
    finish_reason: str = "stop"     # "length": the reply was cut at the token limit
    more: tuple[tuple[str, str], ...] = ()   # further choices (content, finish_reason): a reply to n > 1


Script = Callable[[FakeRequest], FakeResponse]


def forecast_lists(obs: np.ndarray, turn: int, pred_len: int = PRED_LEN, count: int = SAMPLES_PER_TURN) -> list[str]:
    """``count`` constant-velocity continuations of ``obs`` (speed factors differ per turn), as
    ``[(x, y), ...]`` texts: what a well-behaved model answers."""
    obs = np.asarray(obs, dtype=np.float64)
    velocity = obs[-1] - obs[-2] if len(obs) > 1 else np.zeros(2)
    out = []
    for k in range(count):
        factor = 0.6 + 0.2 * k + 0.05 * (turn - 1)
        steps = np.arange(1, pred_len + 1, dtype=np.float64)[:, None]
        points = obs[-1] + steps * velocity * factor
        out.append("[" + ", ".join(point_text(x, y) for x, y in points) + "]")
    return out


def valid_reply(request: FakeRequest) -> str:
    """A valid reply to any turn: five lists, one a line."""
    return "\n".join(forecast_lists(request.obs, request.turn))


def linear_script(request: FakeRequest) -> FakeResponse:
    """Every reply valid at the first try (the protocol's cheapest run: 4 calls a pedestrian)."""
    return FakeResponse(valid_reply(request))


@dataclass
class _State:
    lock: threading.Lock = field(default_factory=threading.Lock)
    log: list[FakeRequest] = field(default_factory=list)
    prompt_tokens: int = 0
    completion_tokens: int = 0
    refused: int = 0                 # requests past max_requests


class _Server(ThreadingHTTPServer):
    daemon_threads = True
    request_queue_size = 128  # socketserver's 5 refuses connections of a busy concurrent client
    fake: "FakeChatServer"


class _Handler(BaseHTTPRequestHandler):
    server: _Server
    timeout = 30  # a client that stops sending does not hold a thread for ever
    disable_nagle_algorithm = True  # headers and body go out as two writes: no 40 ms delayed-ACK stall

    def log_message(self, format: str, *args: object) -> None:  # quiet
        pass

    def _send(self, status: int, body: bytes, headers: tuple[tuple[str, str], ...] = ()) -> None:
        try:
            self.send_response(status)
            self.send_header("Content-Type", "application/json")
            self.send_header("Content-Length", str(len(body)))
            for name, value in headers:
                self.send_header(name, value)
            self.end_headers()
            self.wfile.write(body)
        except OSError:
            pass  # the client gave up (a timeout): nothing to answer

    def do_GET(self) -> None:  # noqa: N802 (http.server's naming)
        models = self.server.fake.models
        if self.path.rstrip("/").endswith("/models") and models is not None:
            data = [{"id": m, "object": "model", "created": 0, "owned_by": "fake"} for m in models]
            self._send(200, json.dumps({"object": "list", "data": data}).encode())
        else:
            self._send(404, b'{"error": {"message": "no such route"}}')

    def do_POST(self) -> None:  # noqa: N802 (http.server's naming)
        fake = self.server.fake
        length = int(self.headers.get("Content-Length") or 0)
        route = "chat" if self.path.rstrip("/").endswith("/chat/completions") else "completions"
        if not self.path.rstrip("/").endswith("/completions") or not 0 < length <= MAX_BODY_BYTES:
            self._send(404 if length else 400, b'{"error": {"message": "POST a chat completion to /v1/chat/completions"}}')
            return
        try:
            body = json.loads(self.rfile.read(length))
            assert isinstance(body, dict)
        except (ValueError, AssertionError, OSError):
            self._send(400, b'{"error": {"message": "the body is not a JSON object"}}')
            return
        with fake.state.lock:
            index = len(fake.state.log)
            if index >= fake.max_requests:
                fake.state.refused += 1
                refuse = True
            else:
                refuse = False
                request = FakeRequest(index, body, self.headers.get("Authorization"), route)
                fake.state.log.append(request)
        if refuse:
            self._send(503, b'{"error": {"message": "the fake server\'s request budget is spent"}}')
            return
        if fake.api_key is not None and request.authorization != f"Bearer {fake.api_key}":
            self._send(401, b'{"error": {"message": "Incorrect API key provided", "code": "invalid_api_key"}}')
        else:
            self._answer(fake, request)
        if fake.die_after is not None and index + 1 == fake.die_after:
            threading.Thread(target=fake.stop, daemon=True).start()

    def _answer(self, fake: "FakeChatServer", request: FakeRequest) -> None:
        response = fake.script(request)
        if response.delay_s:
            time.sleep(response.delay_s)
        if response.drop:
            self.close_connection = True
            return
        if response.body is not None:
            self._send(response.status, response.body, response.headers)
            return
        content = response.content
        answers = ((content, response.finish_reason), *response.more)
        prompt = prompt_tokens(request.messages) if request.route == "chat" else count_tokens(request.prompt)
        usage = {"prompt_tokens": prompt, "completion_tokens": sum(count_tokens(text or "") for text, _ in answers)}
        usage["total_tokens"] = usage["prompt_tokens"] + usage["completion_tokens"]
        if response.status == 200:
            with fake.state.lock:
                fake.state.prompt_tokens += usage["prompt_tokens"]
                fake.state.completion_tokens += usage["completion_tokens"]
            payload = {
                "id": f"chatcmpl-fake-{request.index}", "object": "chat.completion", "created": 0, "model": request.body.get("model"),
                "choices": [
                    {"index": i, "message": {"role": "assistant", "content": text}, "finish_reason": finish} if request.route == "chat"
                    else {"index": i, "text": text, "finish_reason": finish}
                    for i, (text, finish) in enumerate(answers)
                ],
                "usage": usage,
            }
        else:
            payload = {"error": {"message": content or f"HTTP {response.status}", "type": "fake"}}
        self._send(response.status, json.dumps(payload).encode(), response.headers)


class FakeChatServer:
    """The server, in a thread, on ``127.0.0.1`` (``port=0``: a free port). A context manager."""

    def __init__(
        self,
        script: Script = linear_script,
        *,
        port: int = 0,
        api_key: str | None = None,
        max_requests: int = 100_000,
        die_after: int | None = None,
        models: tuple[str, ...] | None = None,
    ) -> None:
        self.script = script
        self.models = models
        self.api_key = api_key
        self.max_requests = max_requests
        self.die_after = die_after
        self.state = _State()
        self._httpd = _Server(("127.0.0.1", port), _Handler)
        self._httpd.fake = self
        self._thread: threading.Thread | None = None
        self._stopped = threading.Event()
        self.port = self._httpd.server_address[1]

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}/v1"

    def start(self) -> "FakeChatServer":
        self._thread = threading.Thread(target=self._httpd.serve_forever, kwargs={"poll_interval": 0.05}, daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        """Shut down and close the listening socket (idempotent)."""
        if self._stopped.is_set():
            return
        self._stopped.set()
        if self._thread is not None:  # shutdown() waits for a serve_forever that never ran otherwise
            self._httpd.shutdown()
        self._httpd.server_close()

    @property
    def dead(self) -> bool:
        return self._stopped.is_set()

    def __enter__(self) -> "FakeChatServer":
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    @property
    def requests(self) -> list[FakeRequest]:
        with self.state.lock:
            return list(self.state.log)

    @property
    def count(self) -> int:
        with self.state.lock:
            return len(self.state.log)

    def tokens(self) -> tuple[int, int]:
        """Prompt and completion tokens of the answered requests."""
        with self.state.lock:
            return self.state.prompt_tokens, self.state.completion_tokens

    def reset(self) -> None:
        """Forget the requests and tokens counted so far (arrival indices start again at 0)."""
        with self.state.lock:
            self.state.log.clear()
            self.state.prompt_tokens = self.state.completion_tokens = self.state.refused = 0
