"""``trajprep predict`` against the fake OpenAI-compatible server: the requests it sends (the trained
chat form, the T5 prompt), ``n`` or repeated requests, the predictions file, its scoring, and the
faults a real server cannot be made to produce on demand (429, configuration errors, cut answers).

The corpora are real exports of the eth and hotel test phases; the CLI runs as a user runs it."""

from __future__ import annotations

import json
import time
from pathlib import Path

import pytest

from trajprep.zero.fake_server import FakeChatServer, FakeRequest, FakeResponse

SYSTEM = "You forecast pedestrians' paths."


def answer_text(ped: int = 0, x0: float = 1.0) -> str:
    """A forecast answer in the corpus's words: 12 points along x."""
    points = ", ".join(f"({x0 + 0.1 * i:.2f}, 2.00)" for i in range(12))
    return f"Pedestrian {ped} will move along the trajectory [{points}] for the next 12 frames."


def honouring(request: FakeRequest) -> FakeResponse:
    """Every answer readable; ``n`` answered in full."""
    return FakeResponse(answer_text(), more=tuple((answer_text(x0=1.0 + k), "stop") for k in range(1, request.n)))


def single(request: FakeRequest) -> FakeResponse:
    """One answer a reply whatever ``n`` says (as ``transformers serve`` does)."""
    return FakeResponse(answer_text(x0=float(request.index % 7)))


@pytest.fixture(scope="module")
def corpora(tmp_path_factory: pytest.TempPathFactory, eth_ucy_store: Path, cli) -> dict[str, Path]:
    """The eth and hotel test phases as messages (with a system prompt) and as the paper's JSON."""
    root = tmp_path_factory.mktemp("predict-corpora")
    common = ("export", "--store", eth_ucy_store, "--split", "leave-one-out", "--folds", "eth,hotel", "--phases", "test")
    cli(*common, "--variants", "meter,meter-multimodal", "--format", "messages", "--system-prompt", SYSTEM, "--out", root / "messages")
    cli(*common, "--variants", "meter", "--out", root / "json")
    cli(*common, "--variants", "meter", "--format", "prompt-completion", "--chat-framing", "t5", "--out", root / "prompt-completion")
    return {"messages": root / "messages", "json": root / "json", "prompt-completion": root / "prompt-completion"}


def read_jsonl(path: Path) -> list[dict]:
    return [json.loads(line) for line in path.read_text(encoding="utf-8").splitlines()]


def predict(cli, corpus: Path, server: FakeChatServer, out: Path, *extra: object, fold: str = "eth", variant: str = "meter", check: bool = True):
    return cli("predict", "--corpus", corpus, "--fold", fold, "--variant", variant, "--endpoint", server.url, "--model", "m",
               "--out", out, "--wait-scale", "0", "--no-progress", *extra, check=check)


def test_chat_requests_are_the_trained_turns_and_eval_scores_the_folder(corpora, tmp_path: Path, cli) -> None:
    """A messages corpus: each request is the record's system and user turns exactly as exported
    (the training system prompt from the manifest), n=20 answered in one request per record; two
    folds in one --out; `eval predictions OUT` scores best of 20 per fold and AVG beside the
    baselines, on the records asked (--limit); a single file scores against the chat corpus file."""
    out = tmp_path / "pred"
    exported = {r["id"]: r for r in read_jsonl(corpora["messages"] / "eth-test-8-12-meter.messages.json")}
    with FakeChatServer(honouring, models=("m",)) as server:
        result = predict(cli, corpora["messages"], server, out, "--limit", "5")
        bodies = [r.body for r in server.requests]
        predict(cli, corpora["messages"], server, out, "--limit", "5", fold="hotel")
    assert "5 records answered (100 answers), 5 requests" in result.stdout
    assert "answers: 100 valid" in result.stdout and "n: honoured by the server" in result.stdout
    assert len(bodies) == 5 and all(b["n"] == 20 and b["temperature"] == 1.0 and b["model"] == "m" for b in bodies)
    for body in bodies:
        (rid,) = [i for i, r in exported.items() if r["messages"][:2] == body["messages"]]
        assert body["messages"][0] == {"role": "system", "content": SYSTEM} and len(body["messages"]) == 2 and rid < 5
    lines = read_jsonl(out / "eth-test-meter.jsonl")
    assert [(d["type"], d["id"]) for d in sorted(lines, key=lambda d: d["id"])] == [("forecast", i) for i in range(5)]
    assert all(len(d["prediction"]) == 20 and d["verdicts"] == ["valid"] * 20 and d["usage"]["requests"] == 1 for d in lines)
    assert (out / "hotel-test-meter.jsonl").is_file()   # the eth file is kept beside it
    assert len(read_jsonl(out / "eth-test-meter.jsonl")) == 5
    run = json.loads((out / "predict.json").read_text())
    assert sorted(run["selections"]) == ["eth-test-meter", "hotel-test-meter"]
    report = cli("eval", "predictions", out, "--json", tmp_path / "report.json")
    assert "m (best of 20)" in report.stdout and "AVG" in report.stdout and "Kalman" in report.stdout
    (score,) = json.loads((tmp_path / "report.json").read_text())["scores"]
    assert score["table"]["targets"] == {"eth": 5, "hotel": 5}
    assert set(score["table"]["methods"]) == {"m (best of 20)", "stop", "linear", "kalman"}
    assert score["reports"]["eth"]["types"]["forecast"]["missing"] == 0
    # one file against the chat corpus file itself (its answers are the assistant turns): every
    # record of the file, those not asked missing
    single = cli("eval", "predictions", out / "eth-test-meter.jsonl", "--corpus", corpora["messages"],
                 "--corpus-file", "eth-test-8-12-meter.messages.json")
    assert "forecast    records 181, predicted 5, samples 100, parse failures 0, missing 176" in single.stdout


def test_other_selections_are_kept_and_prune_removes_them(corpora, tmp_path: Path, cli) -> None:
    """The one output-folder rule (docs/reliability.md) for predict: a second selection in the same
    --out keeps the first's file (a note counts it); --prune removes it, printed, with its entry in
    predict.json; a file trajprep did not write stays."""
    out = tmp_path / "pred"
    with FakeChatServer(honouring, models=("m",)) as server:
        predict(cli, corpora["messages"], server, out, "--limit", "2")
        (out / "mine.txt").write_text("a user's file\n")
        kept = predict(cli, corpora["messages"], server, out, "--limit", "2", fold="hotel")
        assert "note: kept 1 file of other selections" in kept.stderr and (out / "eth-test-meter.jsonl").is_file()
        pruned = predict(cli, corpora["messages"], server, out, "--limit", "2", "--samples", "3", "--prune", variant="meter-multimodal")
    assert f"removed {out / 'eth-test-meter.jsonl'}" in pruned.stdout and f"removed {out / 'hotel-test-meter.jsonl'}" in pruned.stdout
    assert sorted(p.name for p in out.iterdir() if not p.name.startswith(".")) == ["eth-test-meter-multimodal.jsonl", "mine.txt", "predict.json"]
    assert sorted(json.loads((out / "predict.json").read_text())["selections"]) == ["eth-test-meter-multimodal"]


def test_json_corpus_builds_the_chat_form_export_would_write(corpora, tmp_path: Path, cli) -> None:
    """The paper's JSON corpus with --system-prompt: the requests equal the messages corpus's turns
    (the chat form of trajprep.corpus.chat); a server ignoring n is asked one answer per request."""
    exported = read_jsonl(corpora["messages"] / "eth-test-8-12-meter.messages.json")[:3]
    with FakeChatServer(single) as server:
        result = predict(cli, corpora["json"], server, tmp_path / "pred", "--limit", "3", "--samples", "4", "--system-prompt", SYSTEM,
                         "--concurrency", "1")
        bodies = [r.body for r in server.requests]
    assert "3 records answered (12 answers), 12 requests" in result.stdout and "not honoured (one answer per request)" in result.stdout
    assert "answered 1 of n=4 choices" in result.stderr
    assert [b.get("n") for b in bodies[:4]] == [4, None, None, None]   # asked once, then one at a time
    assert [b["messages"] for b in bodies[::4]] == [r["messages"][:2] for r in exported]


def test_t5_format_sends_the_observation_to_the_completions_endpoint(corpora, tmp_path: Path, cli) -> None:
    """--format t5: POST /v1/completions with the record's `observation` exactly as the prompt
    (read from the JSON corpus, and rebuilt the same from a plain-framed messages corpus)."""
    json_records = read_jsonl(corpora["json"] / "eth-test-8-12-meter.json")[:2]
    for name in ("json", "messages"):
        with FakeChatServer(honouring) as server:
            result = predict(cli, corpora[name], server, tmp_path / name, "--limit", "2", "--samples", "3", "--format", "t5")
            requests = server.requests
        assert "2 records answered (6 answers), 2 requests" in result.stdout and "/v1/completions" in result.stderr
        assert all(r.route == "completions" and "messages" not in r.body for r in requests)
        assert sorted(r.prompt for r in requests) == sorted(r["observation"] for r in json_records)
    assert read_jsonl(tmp_path / "json" / "eth-test-meter.jsonl")[0]["prediction"][0] == answer_text()


def test_429_is_re_sent_after_retry_after(corpora, tmp_path: Path, cli) -> None:
    """HTTP 429 with retry-after-ms: the request is sent again after the wait, not counted as a
    failure; every record still gets its answers."""
    def script(request: FakeRequest) -> FakeResponse:
        if request.index % 2 == 0:
            return FakeResponse("slow down", status=429, headers=(("retry-after-ms", "20"),))
        return honouring(request)

    with FakeChatServer(script) as server:
        result = predict(cli, corpora["messages"], server, tmp_path / "pred", "--limit", "3", "--samples", "2", "--concurrency", "1")
        count = server.count
    assert "3 records answered (6 answers), 6 requests" in result.stdout and "3 rate-limited (429) re-sent" in result.stdout
    assert count == 6


def test_configuration_error_stops_at_once_and_the_fixed_command_runs(corpora, tmp_path: Path, cli) -> None:
    """A wrong key (401) ends the run at once with the server's message, before any wait and with
    nothing recorded; the command with the key then runs in the same --out."""
    out = tmp_path / "pred"
    with FakeChatServer(honouring, api_key="sekret", models=("m",)) as server:
        started = time.monotonic()
        wrong = predict(cli, corpora["messages"], server, out, "--limit", "2", "--wait-scale", "1", check=False)
        assert wrong.returncode == 2 and time.monotonic() - started < 15
        assert wrong.stderr.strip().splitlines()[-1].startswith("error: ") and "Incorrect API key provided" in wrong.stderr
        assert (out / "eth-test-meter.jsonl").read_text() == ""
        fixed = cli("predict", "--corpus", corpora["messages"], "--fold", "eth", "--variant", "meter", "--endpoint", server.url,
                    "--model", "m", "--out", out, "--limit", "2", "--no-progress", env={"OPENAI_API_KEY": "sekret"})
    assert "2 records answered (40 answers)" in fixed.stdout
    assert "sekret" not in json.dumps(json.loads((out / "predict.json").read_text()))


def test_cut_answers_are_counted_as_length(corpora, tmp_path: Path, cli) -> None:
    """Answers the server cut at the token limit (finish_reason length, unreadable) are kept,
    counted apart (verdict `length`) and scored as failures."""
    def script(request: FakeRequest) -> FakeResponse:
        return FakeResponse(answer_text()[:40], finish_reason="length", more=((answer_text(), "stop"),) * (request.n - 1))

    out = tmp_path / "pred"
    with FakeChatServer(script) as server:
        result = predict(cli, corpora["messages"], server, out, "--limit", "2", "--samples", "3", "--max-tokens", "16")
        assert server.requests[0].body["max_tokens"] == 16
    assert "answers: 4 valid, 2 length" in result.stdout
    assert "2 answers cut off at the token limit (--max-tokens 16)" in result.stdout
    lines = read_jsonl(out / "eth-test-meter.jsonl")
    assert all(d["verdicts"] == ["length", "valid", "valid"] and d["finish_reasons"] == ["length", "stop", "stop"] for d in lines)
    report = cli("eval", "predictions", out)
    assert "parse failures 2" in report.stdout


def test_resume_cuts_a_torn_line_and_asks_only_what_is_missing(corpora, tmp_path: Path, cli) -> None:
    """A predictions file with a torn last line (a kill mid-write): the next run cuts it and asks
    only the records not in the file; the finished lines stay byte for byte."""
    out = tmp_path / "pred"
    with FakeChatServer(honouring) as server:
        predict(cli, corpora["messages"], server, out, "--limit", "3", "--samples", "2")
        path = out / "eth-test-meter.jsonl"
        lines = path.read_bytes().splitlines(keepends=True)
        path.write_bytes(lines[0] + lines[1] + lines[2][:50])
        server.reset()
        result = predict(cli, corpora["messages"], server, out, "--limit", "3", "--samples", "2")
        assert server.count == 1
    assert "dropped a torn last line" in result.stderr and "2 records already in eth-test-meter.jsonl, 1 to run" in result.stderr
    assert path.read_bytes().startswith(lines[0] + lines[1]) and len(read_jsonl(path)) == 3


def test_other_settings_for_a_finished_selection_are_refused(corpora, tmp_path: Path, cli) -> None:
    """The same selection with another sample count, or a system prompt the chat corpus was not
    exported with, is refused (exit 2) and the file is left as it is."""
    out = tmp_path / "pred"
    with FakeChatServer(honouring) as server:
        predict(cli, corpora["messages"], server, out, "--limit", "1", "--samples", "2")
        before = (out / "eth-test-meter.jsonl").read_bytes()
        other = predict(cli, corpora["messages"], server, out, "--limit", "1", "--samples", "3", check=False)
        prompt = predict(cli, corpora["messages"], server, tmp_path / "p2", "--system-prompt", "Other.", check=False)
    assert other.returncode == 2 and "samples 2 -> 3" in other.stderr and (out / "eth-test-meter.jsonl").read_bytes() == before
    assert prompt.returncode == 2 and "not this --system-prompt" in prompt.stderr


def test_a_folder_not_written_by_trajprep_is_refused(corpora, tmp_path: Path, cli) -> None:
    """--out that holds someone else's files is refused before any request."""
    out = tmp_path / "mine"
    out.mkdir()
    (out / "notes.txt").write_text("keep me")
    with FakeChatServer(honouring) as server:
        result = predict(cli, corpora["messages"], server, out, "--limit", "1", check=False)
        assert server.count == 0
    assert result.returncode == 2 and "not written by trajprep" in result.stderr and (out / "notes.txt").read_text() == "keep me"


def test_a_changed_digit_in_a_predictions_line_is_named(corpora, tmp_path: Path, cli) -> None:
    """A finished line whose answer text changed (still valid JSON) no longer matches its
    line_sha256: the resumed run names the file and line (exit 2) instead of trusting it."""
    out = tmp_path / "pred"
    with FakeChatServer(honouring) as server:
        predict(cli, corpora["messages"], server, out, "--limit", "2", "--samples", "2")
        path = out / "eth-test-meter.jsonl"
        first, second = path.read_text().splitlines(keepends=True)
        path.write_text(first + second.replace("(1.00, 2.00)", "(1.00, 2.01)", 1))
        result = predict(cli, corpora["messages"], server, out, "--limit", "3", "--samples", "2", check=False)
    assert result.returncode == 2 and f"{path}:2: damaged (the line does not match its line_sha256)" in result.stderr


def test_a_server_refusing_n_is_asked_one_answer_per_request(corpora, tmp_path: Path, cli) -> None:
    """A server answering HTTP 400 to n > 1 (as some do: "n must be 1") is asked again without n,
    by every record in flight, and the run goes on one answer per request; off a terminal the
    progress comes as plain lines on stderr."""
    def script(request: FakeRequest) -> FakeResponse:
        if "n" in request.body:
            return FakeResponse("'n' must be 1 for this model", status=400)
        return FakeResponse(answer_text())

    with FakeChatServer(script) as server:
        result = cli("predict", "--corpus", corpora["messages"], "--fold", "eth", "--variant", "meter", "--endpoint", server.url,
                     "--model", "m", "--out", tmp_path / "pred", "--limit", "4", "--samples", "3", "--concurrency", "4", "--wait-scale", "0")
        refused = sum("n" in r.body for r in server.requests)
    assert "4 records answered (12 answers)" in result.stdout and "answers: 12 valid" in result.stdout
    assert "n: not honoured" in result.stdout and result.stderr.count("refused n=3") == 1 and 1 <= refused <= 4
    assert f"{12 + refused} requests" in result.stdout
    assert "predict: started, 0/4 rec" in result.stderr and "predict: done, 4 rec" in result.stderr


def test_a_compressed_selection_is_refused(eth_ucy_store: Path, tmp_path: Path, cli) -> None:
    """predict reads plain single files: a gzip export of the selection is refused with what to do
    (exit 2, no request, no folder)."""
    corpus = tmp_path / "gz"
    cli("export", "--store", eth_ucy_store, "--split", "leave-one-out", "--folds", "eth", "--phases", "test", "--variants", "meter",
        "--compress", "gzip", "--out", corpus)
    with FakeChatServer(honouring) as server:
        result = predict(cli, corpus, server, tmp_path / "pred", check=False)
        assert server.count == 0
    assert result.returncode == 2 and "compressed gzip" in result.stderr and "without --shards/--compress" in result.stderr
    assert not (tmp_path / "pred").exists()


def test_a_trial_run_is_continued_by_a_larger_limit(corpora, tmp_path: Path, cli) -> None:
    """--limit 2 then --limit 4 in the same --out: the second run asks only records 2 and 3, and
    the folder is scored on the 4 records."""
    out = tmp_path / "pred"
    with FakeChatServer(honouring) as server:
        predict(cli, corpora["messages"], server, out, "--limit", "2", "--samples", "2")
        server.reset()
        more = predict(cli, corpora["messages"], server, out, "--limit", "4", "--samples", "2")
        assert server.count == 2
    assert "2 records already in eth-test-meter.jsonl, 2 to run" in more.stderr
    assert sorted(d["id"] for d in read_jsonl(out / "eth-test-meter.jsonl")) == [0, 1, 2, 3]
    assert "targets: eth 4" in cli("eval", "predictions", out).stdout


def test_prompt_completion_corpus_sends_its_prompt_turns(corpora, tmp_path: Path, cli) -> None:
    """A prompt-completion corpus (t5 framing, no system prompt): each request is the record's
    `prompt` turns exactly; with --format t5 its user text is the T5 prompt as it is."""
    exported = read_jsonl(corpora["prompt-completion"] / "eth-test-8-12-meter.prompt-completion.json")[:2]
    with FakeChatServer(honouring) as server:
        predict(cli, corpora["prompt-completion"], server, tmp_path / "chat", "--limit", "2", "--samples", "2")
        predict(cli, corpora["prompt-completion"], server, tmp_path / "t5", "--limit", "2", "--samples", "2", "--format", "t5")
        requests = server.requests
    chat, t5 = requests[:2], requests[2:]
    assert sorted(json.dumps(r.body["messages"]) for r in chat) == sorted(json.dumps(e["prompt"]) for e in exported)
    assert sorted(r.prompt for r in t5) == sorted(e["prompt"][0]["content"] for e in exported)
