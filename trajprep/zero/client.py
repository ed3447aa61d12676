"""Run the zero-shot protocol against an OpenAI-compatible Chat Completions server (asyncio + httpx).

This is trajprep's one client of a generation server: ``trajprep zero-shot run`` (:func:`run_targets`)
and ``trajprep predict`` (:mod:`trajprep.predict`) both drive :func:`run_pool` and
:class:`ChatClient`; the chat API (``messages``) or the completions API (``prompt``, ``api=
"completions"``), ``n`` and other fields through ``extra``, every answer of a reply in ``choices``.

- **Concurrency**: ``concurrency`` conversations in flight, each strictly sequential (a turn needs
  the previous reply); pedestrians are started in order.
- **The spec's waits**: a failed call (an HTTP error, a timeout, a malformed body) is rule 1, a
  counted retry after 30-60 s; a reply saying ``Rate limit reached`` is rule 2, 20-40 s, not
  counted. ``wait_scale`` multiplies both (0 for a local server).
- **HTTP 429** is the transport's business, not the protocol's: the call is repeated after
  ``Retry-After`` / ``retry-after-ms`` (or an exponential backoff), uncounted, up to
  ``max_rate_limit_retries`` times (then it is a failed call). A 429 for an exhausted quota,
  400/401/403/404/422 and a body saying the model is unknown end the run at once with the server's
  message: they are the request's fault (a wrong ``--model``, key or option), so every call would
  fail the same way.
- **Before the run** ``GET /v1/models`` is asked once: an endpoint that cannot be reached ends the
  run at once (a wrong port or host); a model the listing lacks is said plainly, and a failed call
  before any call succeeded then ends the run (a server that cannot load the model).
- **A dead server** ends the run too: ``max_consecutive_failures`` failed calls in a row (no answer
  between them) raise :class:`EndpointError` rather than give up pedestrian after pedestrian.
- **``finish_reason``** is read: a reply cut off at the token limit that the checks reject is the
  verdict ``length`` (counted as any wrong answer); ``max_tokens`` is sent only when asked for (the
  paper sent none).
- **Rejected replies** (the first ``keep_rejected`` of each pedestrian: text, verdict, turn,
  temperature) go to ``rejected.jsonl`` beside the dump; waits of ``LONG_WAIT_S`` or more are
  announced (what failed, when the call is retried) through ``on_event``.
- **Resumable**: finished conversations are appended to the dump as they end (durably); one in
  flight when the run stops is not recorded and is asked again by the next run.
- **The key** comes from the caller (the CLI reads it from an environment variable), is sent only
  as the ``Authorization`` header, and is masked in any text that is shown.

Every wait goes through the ``sleep`` coroutine the caller passes, so tests run without waiting.
"""

from __future__ import annotations

import asyncio
import email.utils
import random
import re
import time
from collections.abc import Awaitable, Callable, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import httpx
import numpy as np

from trajprep.zero.dump import (
    DUMP, DumpRecord, DumpWriter, RejectedWriter, check_run_dir, cut_torn_tail, drop_orphan_rejected, locked, new_run, prune_dump, read_dump,
    read_run, write_run,
)
from trajprep.zero.protocol import API_FAILURE_WAIT, MAX_RETRIES, RATE_LIMIT_WAIT, Conversation
from trajprep.zero.errors import EndpointError, ZeroShotError
from trajprep.zero.targets import Prompts, Target

Sleep = Callable[[float], Awaitable[None]]
Event = Callable[[str], None]

LONG_WAIT_S = 5.0            # a wait at least this long is announced (one line)
REPEAT_NOTICE_S = 10.0       # the same failure is announced again only after this many seconds
MAX_REJECTED_CHARS = 4000    # a kept rejected reply is cut to this many characters (its length is kept)
# HTTP statuses that are the request's fault: the same request can never succeed
REQUEST_ERRORS = (400, 401, 403, 404, 422)
# a body saying the model is unknown, whatever its status (OpenAI, vLLM, Ollama, transformers serve)
# the routes of the two OpenAI generation APIs (chat: messages in, message out; completions: text in, text out)
APIS: dict[str, str] = {"chat": "/chat/completions", "completions": "/completions"}
_MODEL_UNKNOWN = re.compile(
    r"model_not_found|model[^.\n]{0,120}?(?:does not exist|not found|is not served)|pinned to", re.IGNORECASE,
)


class ApiFailure(Exception):
    """One call failed (rule 1: a counted retry); internal."""


class BudgetExhausted(Exception):
    """``max_requests`` requests were sent; internal."""


@dataclass(frozen=True)
class ClientOptions:
    endpoint: str
    model: str
    api_key: str | None = field(default=None, repr=False)
    concurrency: int = 8
    max_requests: int | None = None       # HTTP requests this run may send (429 re-sends included)
    timeout_s: float = 120.0              # one call, connect to last byte
    wait_scale: float = 1.0               # multiplies the spec's waits (rules 1 and 2)
    max_consecutive_failures: int = 10    # failed calls in a row, run-wide, before the run stops
    max_rate_limit_retries: int = 30      # 429s of one call before it counts as failed
    max_backoff_s: float = 60.0           # 429 without Retry-After: 1, 2, 4, ... s (jittered), at most this
    max_retry_after_s: float = 600.0      # a longer Retry-After is cut to this
    max_tokens: int | None = None         # sent as max_tokens when set; None: the server's own limit (the paper's way)
    keep_rejected: int = 5                # rejected replies kept per pedestrian (rejected.jsonl); 0: none
    check_models: bool = True             # GET /v1/models once before the run
    api: str = "chat"                     # "chat": POST /chat/completions (messages); "completions": POST /completions (prompt)
    # what a run that stopped can say about resuming (the dump of zero-shot, the predictions of predict)
    resume_hint: str = "finished conversations are in the dump: run the same command again to resume"

    def __post_init__(self) -> None:
        if not self.endpoint.startswith(("http://", "https://")):
            raise ZeroShotError(f"--endpoint {self.endpoint}: not an http:// or https:// URL")
        if self.concurrency < 1 or (self.max_requests is not None and self.max_requests < 1):
            raise ZeroShotError("concurrency and max_requests must be positive")
        if self.timeout_s <= 0 or self.wait_scale < 0:
            raise ZeroShotError("the timeout must be positive and the wait scale not negative")
        if (self.max_tokens is not None and self.max_tokens < 1) or self.keep_rejected < 0:
            raise ZeroShotError("max_tokens must be positive and keep_rejected not negative")
        if self.api not in APIS:
            raise ZeroShotError(f"unknown API {self.api!r}; choose from {', '.join(APIS)}")

    @property
    def base(self) -> str:
        """The endpoint without a trailing ``/chat/completions`` or ``/completions`` (either may be given)."""
        base = self.endpoint.rstrip("/")
        for route in APIS.values():
            if base.endswith(route):
                return base[: -len(route)]
        return base

    @property
    def url(self) -> str:
        return self.base + APIS[self.api]

    @property
    def models_url(self) -> str:
        return self.base + "/models"


@dataclass
class RunStats:
    """What this run did so far (the progress bar shows it)."""

    todo: int = 0
    done: int = 0
    gave_up: int = 0
    requests: int = 0
    prompt_tokens: int = 0
    completion_tokens: int = 0
    rate_limited: int = 0
    failed_calls: int = 0
    already_done: int = 0
    length_cut: int = 0                   # replies with finish_reason "length" (valid or not)
    reasons: dict[str, int] = field(default_factory=dict)   # verdicts of this run's calls
    stopped: str | None = None            # why the run ended early ("max_requests"), if it did
    # pedestrians of other selections (folds, --limit) in the dump, by fold: kept, or removed (prune)
    others_kept: dict[str, int] = field(default_factory=dict)
    others_removed: dict[str, int] = field(default_factory=dict)

    @property
    def tokens(self) -> int:
        return self.prompt_tokens + self.completion_tokens


@dataclass(frozen=True)
class Choice:
    """One generated answer of a reply (a reply to ``n`` > 1 has several)."""

    content: str
    finish_reason: str | None = None

    @property
    def cut(self) -> bool:
        """The server stopped this answer at its token limit."""
        return self.finish_reason == "length"


@dataclass(frozen=True)
class ChatResult:
    """A reply: its first answer (``content``, ``finish_reason``: what the zero-shot protocol reads),
    every answer (``choices``) and the server's token counts."""

    content: str
    prompt_tokens: int
    completion_tokens: int
    finish_reason: str | None = None
    choices: tuple[Choice, ...] = ()

    @property
    def cut(self) -> bool:
        """The server stopped the reply at its token limit."""
        return self.finish_reason == "length"


def server_message(response: httpx.Response) -> str:
    """The error text of a response: OpenAI's ``error.message``, FastAPI's ``detail``, or the body.

    >>> server_message(httpx.Response(400, json={"detail": "Server is pinned to 'a'; requested 'b'."}))
    "Server is pinned to 'a'; requested 'b'."
    >>> server_message(httpx.Response(404, json={"error": {"message": "The model `x` does not exist", "code": "model_not_found"}}))
    'The model `x` does not exist (model_not_found)'
    """
    try:
        data = response.json()
    except ValueError:
        data = None
    if isinstance(data, dict):
        error = data.get("error")
        if isinstance(error, dict) and error.get("message"):
            code = error.get("code")
            return str(error["message"]) + (f" ({code})" if code and str(code) not in str(error["message"]) else "")
        for value in (error, data.get("detail"), data.get("message")):
            if isinstance(value, str) and value:
                return value
    text = " ".join(response.text.split())
    return text or (response.reason_phrase or "no body")


def mask(text: str, secret: str | None) -> str:
    """``text`` with ``secret`` replaced (server messages may echo the key)."""
    return text.replace(secret, "***") if secret else text


def retry_after(headers: httpx.Headers, now: float | None = None) -> float | None:
    """Seconds a 429 asks to wait: ``retry-after-ms``, or ``Retry-After`` (seconds or an HTTP date).

    >>> retry_after(httpx.Headers({"Retry-After": "3"})), retry_after(httpx.Headers({"retry-after-ms": "250"}))
    (3.0, 0.25)
    """
    ms = headers.get("retry-after-ms")
    if ms is not None:
        try:
            return max(0.0, float(ms) / 1000.0)
        except ValueError:
            pass
    value = headers.get("retry-after")
    if value is None:
        return None
    try:
        return max(0.0, float(value))
    except ValueError:
        pass
    try:
        when = email.utils.parsedate_to_datetime(value)
    except (TypeError, ValueError):
        return None
    return max(0.0, when.timestamp() - (time.time() if now is None else now))


class ChatClient:
    """One OpenAI-compatible endpoint: a call is a POST of ``model``, ``messages`` (or ``prompt``
    for the completions API), ``temperature`` (and ``max_tokens`` when set, then any ``extra``
    fields such as ``n``)."""

    def __init__(
        self, http: httpx.AsyncClient, options: ClientOptions, stats: RunStats, sleep: Sleep, rng: random.Random,
        on_update: Callable[[RunStats, bool], None] | None = None, on_event: Event | None = None,
    ) -> None:
        self.http = http
        self.on_update = on_update
        self.on_event = on_event
        self.options = options
        self.stats = stats
        self.sleep = sleep
        self.rng = rng
        self.consecutive_failures = 0
        self.succeeded = False                   # some call of this run got a chat completion
        self.listed: list[str] | None = None     # the server's models (GET /v1/models), None: not known
        self.cut_announced = False
        self._announced: dict[str, float] = {}
        self.headers = {"Content-Type": "application/json"}
        if options.api_key:
            self.headers["Authorization"] = f"Bearer {options.api_key}"

    def _take_request(self) -> None:
        limit = self.options.max_requests
        if limit is not None and self.stats.requests >= limit:
            self.stats.stopped = "max_requests"
            raise BudgetExhausted()
        self.stats.requests += 1

    def _show(self, text: str) -> str:
        return mask(text, self.options.api_key)[:300]

    def event(self, text: str, *, key: str | None = None) -> None:
        """Say one line; the same ``key`` again within ``REPEAT_NOTICE_S`` is not repeated."""
        if self.on_event is None:
            return
        now = time.monotonic()
        if key is not None:
            if now - self._announced.get(key, -1e9) < REPEAT_NOTICE_S:
                return
            self._announced[key] = now
        self.on_event(text)

    @property
    def model_unlisted(self) -> bool:
        return self.listed is not None and self.options.model not in self.listed

    def _listing(self) -> str:
        if not self.listed:
            return "it lists no model"
        shown = ", ".join(self.listed[:8]) + (f", ... ({len(self.listed)} in all)" if len(self.listed) > 8 else "")
        return f"it lists: {shown}"

    async def check_models(self) -> None:
        """``GET /v1/models`` once: an endpoint that cannot be reached ends the run (:class:`EndpointError`);
        a refused key too; a model the listing lacks is announced (a server may load models it does
        not list, so the run goes on until a call fails)."""
        url = self.options.models_url
        wait = min(self.options.timeout_s, 30.0)
        try:
            async with asyncio.timeout(wait):
                response = await self.http.get(url, headers=self.headers)
        except (httpx.ConnectError, httpx.ConnectTimeout, httpx.UnsupportedProtocol, OSError) as exc:
            what = self._show(str(exc)) or "timed out"
            raise EndpointError(
                f"{url}: cannot reach the server ({type(exc).__name__}: {what}); check --endpoint (host and port) and that the server is running"
            ) from None
        except (httpx.HTTPError, TimeoutError) as exc:  # it is there, but busy or odd: let the calls tell
            self.event(f"note: {url} did not answer ({type(exc).__name__}: {self._show(str(exc)) or f'nothing within {wait:g} s'}): model not checked")
            return
        if response.status_code in (401, 403):
            raise EndpointError(f"{url}: HTTP {response.status_code} (check the API key): {self._show(server_message(response))}")
        try:
            data = response.json()["data"] if response.status_code == 200 else None
            listed = [str(m["id"]) for m in data] if isinstance(data, list) else None
        except (ValueError, KeyError, TypeError):
            listed = None
        if listed is None:
            self.event(f"note: {url} gives no model list (HTTP {response.status_code}): model {self.options.model!r} not checked")
            return
        self.listed = listed
        if self.model_unlisted:
            self.event(
                f"note: the server does not list model {self.options.model!r} ({self._listing()}); "
                "if the first call fails the run stops: check --model"
            )

    def _refused(self, response: httpx.Response) -> EndpointError:
        status = response.status_code
        model_unknown = bool(_MODEL_UNKNOWN.search(response.text))
        if status in (401, 403):
            fix = "check the API key"
        elif model_unknown:
            fix = "check --model" + (f"; the server {self._listing()}" if self.listed is not None else "")
        elif status == 404:
            fix = "check --endpoint (the base URL, e.g. http://127.0.0.1:8000/v1) and --model"
        else:
            fix = "check --model and the options sent (--max-tokens)"
        error = EndpointError(f"{self.options.url}: HTTP {status} ({fix}): {self._show(server_message(response))}")
        error.status = status  # predict tells a refused n (400/422) from other refusals
        return error

    async def complete(
        self, messages: list[dict[str, str]] | str, temperature: float, usage: dict[str, int], *, extra: dict[str, object] | None = None,
    ) -> ChatResult:
        """One protocol call (429s repeated inside it); :class:`ApiFailure` when it fails.

        ``messages``: the chat turns, or the prompt text of the completions API (``api="completions"``)."""
        prompt_key = "messages" if self.options.api == "chat" else "prompt"
        if isinstance(messages, str) != (prompt_key == "prompt"):
            raise TypeError(f"the {self.options.api} API takes {'a prompt text' if prompt_key == 'prompt' else 'chat messages'}")
        body: dict[str, object] = {"model": self.options.model, prompt_key: messages, "temperature": temperature}
        if self.options.max_tokens is not None:
            body["max_tokens"] = self.options.max_tokens
        body.update(extra or {})
        limited = 0
        while True:
            self._take_request()
            usage["requests"] += 1
            try:
                async with asyncio.timeout(self.options.timeout_s):
                    response = await self.http.post(self.options.url, json=body, headers=self.headers)
            except (httpx.HTTPError, TimeoutError, OSError) as exc:
                what = self._show(str(exc)) or f"no reply within --timeout {self.options.timeout_s:g} s"
                raise ApiFailure(f"{type(exc).__name__}: {what}") from None
            if response.status_code == 429:
                self.consecutive_failures = 0  # the server is there: it is pacing us
                text = response.text
                if "insufficient_quota" in text:
                    raise EndpointError(f"{self.options.url}: HTTP 429, quota exhausted: {self._show(text)}")
                limited += 1
                self.stats.rate_limited += 1
                if limited > self.options.max_rate_limit_retries:
                    raise ApiFailure(f"HTTP 429 {limited} times in a row")
                wait = retry_after(response.headers)
                if wait is None:
                    wait = self.rng.uniform(0.5, 1.0) * min(self.options.max_backoff_s, 2.0 ** (limited - 1))
                wait = min(wait, self.options.max_retry_after_s)
                if wait >= LONG_WAIT_S:
                    self.event(f"HTTP 429 (rate limited): {self._show(server_message(response))[:120]}; retrying in {wait:.0f} s", key="429")
                await self.sleep(wait)
                continue
            if response.status_code in REQUEST_ERRORS or (response.status_code not in (502, 503, 504) and response.status_code >= 400 and _MODEL_UNKNOWN.search(response.text)):
                raise self._refused(response)
            if response.status_code >= 400:
                raise ApiFailure(f"HTTP {response.status_code}: {self._show(server_message(response))}")
            result = _chat_result(response, self.options.api)
            if result is None:
                what = "a chat completion" if self.options.api == "chat" else "a completion"
                raise ApiFailure(f"HTTP {response.status_code}: not {what}: {self._show(response.text)}")
            self.consecutive_failures = 0
            self.succeeded = True
            usage["prompt_tokens"] += result.prompt_tokens
            usage["completion_tokens"] += result.completion_tokens
            self.stats.prompt_tokens += result.prompt_tokens
            self.stats.completion_tokens += result.completion_tokens
            if result.cut:
                self.stats.length_cut += 1
                usage["length_cut"] = usage.get("length_cut", 0) + 1
            return result

    def notify(self) -> None:
        if self.on_update:
            self.on_update(self.stats, False)

    def failed(self, reason: str) -> None:
        """Count a failed call run-wide; too many in a row and the endpoint is taken for dead. A call
        failing before any succeeded, for a model the server does not list, ends the run at once."""
        self.stats.failed_calls += 1
        self.consecutive_failures += 1
        if self.model_unlisted and not self.succeeded:
            raise EndpointError(
                f"{self.options.url}: the call failed ({reason}) and the server does not list model {self.options.model!r} "
                f"({self._listing()}): check --model (a name the server serves), or the server's log"
            )
        if self.consecutive_failures >= self.options.max_consecutive_failures:
            raise EndpointError(
                f"{self.options.url}: {self.consecutive_failures} calls in a row failed (last: {reason}); {self.options.resume_hint}"
            )

    def announce_cut(self, result: ChatResult) -> None:
        """The first reply cut off at the token limit (and rejected for it) is said at once, once."""
        if self.cut_announced:
            return
        self.cut_announced = True
        limit = f"--max-tokens {self.options.max_tokens}" if self.options.max_tokens else "the server's own limit (no --max-tokens sent)"
        self.event(
            f"warning: a reply was cut off at the token limit ({result.completion_tokens:,} tokens, finish_reason 'length', {limit}) "
            "and counted as a retry: raise --max-tokens, or the server's limit, if replies need more"
        )


def _choice(choice: dict, api: str) -> Choice:
    content = choice["message"].get("content") if api == "chat" else choice["text"]
    finish = choice.get("finish_reason")
    return Choice("" if content is None else str(content), None if finish is None else str(finish))


def _chat_result(response: httpx.Response, api: str = "chat") -> ChatResult | None:
    """The reply's answers in the server's ``index`` order (None: not a completion of ``api``)."""
    try:
        data = response.json()
        raw = data["choices"]
        if not raw:
            return None
        # a server may list choices out of order; their index says which is which
        ordered = sorted(raw, key=lambda c: c.get("index", 0)) if len(raw) > 1 else raw
        choices = tuple(_choice(c, api) for c in ordered)
        usage = data.get("usage") or {}
        return ChatResult(
            content=choices[0].content,
            prompt_tokens=int(usage.get("prompt_tokens") or 0),
            completion_tokens=int(usage.get("completion_tokens") or 0),
            finish_reason=choices[0].finish_reason,
            choices=choices,
        )
    except (ValueError, KeyError, IndexError, TypeError, AttributeError):
        return None


def _clock(seconds: float) -> str:
    return time.strftime("%H:%M:%S", time.localtime(time.time() + seconds))


async def converse(target: Target, client: ChatClient, options: ClientOptions) -> tuple[DumpRecord, dict | None]:
    """One pedestrian's whole conversation (the spec's loop, driving :class:`Conversation`), and its
    rejected replies (the first ``keep_rejected``; None when there were none)."""
    conv = Conversation(target.obs, pred_len=len(target.pred))
    usage = {"requests": 0, "prompt_tokens": 0, "completion_tokens": 0}
    kept: list[dict] = []
    rejected = 0

    def reject(reason: str, text: str, temperature: float, finish_reason: str | None) -> None:
        nonlocal rejected
        rejected += 1
        if len(kept) < options.keep_rejected:
            kept.append({
                "turn": conv.turn + 1, "call": conv.turns[-1].calls, "temperature": temperature, "reason": reason,
                "finish_reason": finish_reason, "chars": len(text), "text": text[:MAX_REJECTED_CHARS],
            })

    while not conv.finished:
        messages, temperature = conv.next_request()
        turn = conv.turn
        try:
            result = await client.complete(messages, temperature, usage)
        except ApiFailure as exc:
            client.notify()
            client.stats.reasons["api_error"] = client.stats.reasons.get("api_error", 0) + 1
            reject("api_error", str(exc), temperature, None)
            client.failed(str(exc))  # may end the run (EndpointError): this conversation is then not recorded
            conv.api_failed()
            if not conv.finished:
                wait = client.rng.uniform(*API_FAILURE_WAIT) * options.wait_scale
                if wait >= LONG_WAIT_S:
                    client.event(
                        f"{target.custom_id} turn {turn + 1}: {exc}; retry {conv.turns[-1].retries}/{MAX_RETRIES} in {wait:.0f} s (at {_clock(wait)})",
                        key=str(exc)[:80],
                    )
                await client.sleep(wait)
            continue
        client.notify()
        verdict = conv.feed(result.content, cut=result.cut)
        client.stats.reasons[verdict.reason] = client.stats.reasons.get(verdict.reason, 0) + 1
        if verdict.reason != "valid":
            reject(verdict.reason, result.content, temperature, result.finish_reason)
        if verdict.reason == "length":
            client.announce_cut(result)
        if verdict.reason == "rate_limited":
            wait = client.rng.uniform(*RATE_LIMIT_WAIT) * options.wait_scale
            if wait >= LONG_WAIT_S:
                client.event(f"{target.custom_id} turn {turn + 1}: the reply says 'Rate limit reached'; retrying in {wait:.0f} s (at {_clock(wait)})", key="rate")
            await client.sleep(wait)
    record = DumpRecord(
        target=target, model=options.model, status=conv.status or "gave_up", replies=conv.replies, samples=conv.samples,
        turns=[t.to_dict() for t in conv.turns], usage=usage,
    )
    kept_line = {"custom_id": target.custom_id, "rejected": kept, "more": rejected - len(kept)} if kept else None
    return record, kept_line


Handle = Callable[[object, "ChatClient"], Awaitable[None]]


async def run_pool(
    items: Iterable[object],
    handle: Handle,
    options: ClientOptions,
    stats: RunStats,
    *,
    sleep: Sleep = asyncio.sleep,
    rng: random.Random | None = None,
    transport: httpx.AsyncBaseTransport | None = None,
    on_update: Callable[[RunStats, bool], None] | None = None,
    on_event: Event | None = None,
) -> RunStats:
    """The one client loop of zero-shot and predict: ``handle(item, client)`` for every item,
    ``concurrency`` at a time, items started in order, over one :class:`ChatClient` (the models
    check first, when asked). ``handle`` records its item itself (durably, before it returns); a
    spent request budget ends the worker quietly, and the first :class:`ZeroShotError` of any
    worker ends the run (every item in flight is then not recorded)."""
    rng = rng or random.Random()
    queue: Iterator[object] = iter(items)
    limits = httpx.Limits(max_connections=options.concurrency, max_keepalive_connections=options.concurrency)
    # a proxy from the environment is for the outside world, not for a model served on this machine
    local = httpx.URL(options.url).host in ("127.0.0.1", "localhost", "::1")
    async with httpx.AsyncClient(timeout=httpx.Timeout(options.timeout_s), limits=limits, transport=transport, trust_env=not local) as http:
        client = ChatClient(http, options, stats, sleep, rng, on_update, on_event)
        if options.check_models:
            await client.check_models()

        async def worker() -> None:
            for item in queue:  # one shared iterator: every item goes to exactly one worker
                if stats.stopped:
                    return
                try:
                    await handle(item, client)
                except BudgetExhausted:
                    return

        try:
            async with asyncio.TaskGroup() as group:
                for _ in range(options.concurrency):
                    group.create_task(worker())
        except BaseExceptionGroup as failures:
            # the first failure ends every conversation in flight; report it alone
            first = next((e for e in failures.exceptions if isinstance(e, ZeroShotError)), failures.exceptions[0])
            raise first from None
    return stats


async def run_async(
    targets: Iterable[Target],
    writer: DumpWriter,
    options: ClientOptions,
    stats: RunStats,
    *,
    sleep: Sleep = asyncio.sleep,
    rng: random.Random | None = None,
    transport: httpx.AsyncBaseTransport | None = None,
    on_update: Callable[[RunStats, bool], None] | None = None,
    on_event: Event | None = None,
    rejected: RejectedWriter | None = None,
) -> RunStats:
    """Converse about every target (``concurrency`` at a time), appending each finished one (its
    rejected replies first, to ``rejected``)."""

    async def handle(target: Target, client: ChatClient) -> None:
        record, kept = await converse(target, client, options)
        if kept is not None and rejected is not None:
            rejected.append(kept)
        writer.append(record)
        stats.done += 1
        stats.gave_up += record.status == "gave_up"
        if on_update:
            on_update(stats, True)

    return await run_pool(
        targets, handle, options, stats, sleep=sleep, rng=rng, transport=transport, on_update=on_update, on_event=on_event,  # type: ignore[arg-type]
    )


def run_targets(
    targets: Iterable[Target],
    out: Path,
    options: ClientOptions,
    *,
    run_record: dict | None = None,
    sleep: Sleep | None = None,
    rng: random.Random | None = None,
    transport: httpx.AsyncBaseTransport | None = None,
    on_start: Callable[[RunStats], None] | None = None,
    on_update: Callable[[RunStats, bool], None] | None = None,
    on_event: Event | None = None,
    notes: list[str] | None = None,
    prune: bool = False,
) -> RunStats:
    """Run every target not yet in ``out/dump.jsonl`` (the run directory), resumably.

    The one rule for output folders (docs/reliability.md): pedestrians of other selections (other
    folds, or beyond this run's ``--limit``) already in the dump are kept (``stats.others_kept``);
    with ``prune`` their lines (and rejected replies) are removed once this run has ended without an
    error (``stats.others_removed``), and ``run.json`` then names this run's folds only.

    ``run_record``: the ``run.json`` of a new directory (default: model only). A directory whose
    dump holds a finished pedestrian must name the same model; one whose dump holds none (a run
    that failed at once, e.g. on a wrong ``--model``) takes the new model. A torn last line of the
    dump is cut off, and rejected replies of pedestrians not in the dump are dropped (noted in
    ``notes``)."""
    out = Path(out)
    check_run_dir(out)
    with locked(out):
        dump = out / DUMP
        records, torn = read_dump(dump)
        existing = read_run(out)
        record = run_record or new_run(options.model, None, {}, prompts=None, source="run")
        if existing is None:
            write_run(out, record)
        elif existing.get("model") != options.model:
            if records:
                raise ZeroShotError(
                    f"{out}: its dump holds model {existing.get('model')!r}, not {options.model!r}; use another --out for another model"
                )
            # nothing finished was recorded under the old name: the directory is not bound to it
            write_run(out, record)
            if notes is not None:
                notes.append(f"{out}: no finished pedestrian under model {existing.get('model')!r}: the run directory now records {options.model!r}")
        elif run_record is not None and existing.get("split") not in (None, run_record.get("split")):
            raise ZeroShotError(f"{out}: its dump is of split {existing.get('split')!r}, these prompts of {run_record.get('split')!r}; use another --out")
        elif run_record is not None and run_record.get("folds") != existing.get("folds"):
            write_run(out, {**existing, "folds": {**(existing.get("folds") or {}), **(run_record.get("folds") or {})}})
        if torn is not None:
            cut_torn_tail(dump, torn)
            if notes is not None:
                notes.append(torn.message(dump, "dropped"))
        targets = list(targets)
        by_id = {t.custom_id: t for t in targets}
        for line, r in enumerate(records, 1):
            t = by_id.get(r.target.custom_id)
            if t is not None and not (np.array_equal(t.obs, r.target.obs) and np.array_equal(t.pred, r.target.pred)):
                raise ZeroShotError(f"{dump}:{line}: {r.target.custom_id} has other points than the prompts' (a dump of other prompts?); use another --out")
        done = {r.target.custom_id for r in records}
        dropped = drop_orphan_rejected(out, done)
        if dropped and notes is not None:
            notes.append(f"{out}: dropped the rejected replies of {dropped} pedestrian(s) not in the dump (an interrupted run)")
        todo = [t for t in targets if t.custom_id not in done]
        stats = RunStats(todo=len(todo), already_done=len(done))
        others: dict[str, int] = {}
        for r in records:
            if r.target.custom_id not in by_id:
                others[r.target.fold] = others.get(r.target.fold, 0) + 1
        if on_start:
            on_start(stats)
        if todo:
            with DumpWriter(dump) as writer, RejectedWriter(out) as rejected:
                asyncio.run(run_async(
                    todo, writer, options, stats, sleep=sleep or asyncio.sleep, rng=rng, transport=transport, on_update=on_update,
                    on_event=on_event, rejected=rejected,
                ))
        if prune and others:
            stats.others_removed = prune_dump(out, set(by_id))
            run = read_run(out) or record
            write_run(out, {**run, "folds": (run_record or {}).get("folds") or {}})
        else:
            stats.others_kept = others
    return stats


def prompt_targets(prompts: Prompts, folds: Iterable[str] | None = None, limit: int | None = None) -> tuple[list[Target], dict[str, int]]:
    """The targets of ``folds`` of a prompts directory (the first ``limit`` of each), and each fold's size."""
    chosen = list(folds) if folds else prompts.folds
    unknown = [f for f in chosen if f not in prompts.folds]
    if unknown:
        raise ZeroShotError(f"{prompts.root}: no prompts for fold(s) {', '.join(unknown)}; it has {', '.join(prompts.folds)}")
    targets: list[Target] = []
    for fold in chosen:
        for i, target in enumerate(prompts.targets(fold)):
            if limit is not None and i >= limit:
                break
            targets.append(target)
    return targets, {f: prompts.count(f) for f in chosen}
