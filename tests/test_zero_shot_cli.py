"""``trajprep zero-shot`` and ``trajprep eval zero-shot`` on the real ETH/UCY test folds, with the
fake server on 127.0.0.1: prompt counts and strings, a killed and resumed run, the reference dump
format both ways, and the score."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from test_zero_shot_protocol import spec_spans, unescape
from trajprep.eval.baselines import kalman, linear, stop
from trajprep.zero.fake_server import FakeChatServer, FakeRequest, FakeResponse, valid_reply

SPEC_COUNTS = {"eth": (253, 364), "hotel": (445, 1197), "univ": (947, 24334), "zara1": (705, 2356), "zara2": (998, 5910)}


@pytest.fixture(scope="module")
def prompts(tmp_path_factory: pytest.TempPathFactory, eth_ucy_store: Path, cli) -> Path:
    out = tmp_path_factory.mktemp("zero") / "prompts"
    cli("zero-shot", "prompts", "--store", eth_ucy_store, "--split", "leave-one-out", "--out", out)
    return out


def read_jsonl(path: Path) -> list[dict]:
    return [json.loads(line) for line in path.read_text(encoding="utf-8").splitlines()]


def test_prompt_counts_are_the_specs(prompts: Path) -> None:
    manifest = json.loads((prompts / "manifest.json").read_text())
    assert {f: (m["windows"], m["pedestrians"]) for f, m in manifest["folds"].items()} == SPEC_COUNTS
    for fold, (windows, peds) in SPEC_COUNTS.items():
        requests = read_jsonl(prompts / f"{fold}-requests.jsonl")
        targets = read_jsonl(prompts / f"{fold}-targets.jsonl")
        assert len(requests) == len(targets) == peds
        assert [r["custom_id"] for r in requests] == [t["custom_id"] for t in targets]
        assert len({r["custom_id"] for r in requests}) == peds
        assert requests[-1]["custom_id"] == f"{fold}/scene_{windows - 1:04d}/ped_{targets[-1]['ped']:03d}"
        assert {t["scene"] for t in targets} == set(range(windows))


def test_first_requests_are_the_specs_byte_for_byte(prompts: Path, shared_root: Path) -> None:
    spans = [unescape(s) for s in spec_spans(shared_root)]
    system = next(s for s in spans if s.startswith("You are a helpful assistant"))
    template = next(s for s in spans if s.startswith("Forecast the next"))
    line = (prompts / "eth-requests.jsonl").read_text().splitlines()[0]
    target = read_jsonl(prompts / "eth-targets.jsonl")[0]
    coords = "[" + ", ".join(f"({x:.2f}, {y:.2f})" for x, y in target["obs"]) + "]"
    expected = {
        "custom_id": "eth/scene_0000/ped_000", "method": "POST", "url": "/v1/chat/completions",
        "body": {"model": "gpt-3.5-turbo", "messages": [{"role": "system", "content": system},
                                                        {"role": "user", "content": template.format(8, 12, coords)}], "temperature": 0.7},
    }
    assert line == json.dumps(expected, ensure_ascii=False)
    assert coords == "[(13.64, 5.80), (12.09, 5.75), (11.37, 5.80), (10.31, 5.97), (9.57, 6.24), (8.73, 6.34), (7.94, 6.50), (7.17, 6.62)]"
    # the reference formats float64 values: univ's 9.605 is "9.61" (float32, as the corpus has it, says "9.60")
    univ = next(r for r in read_jsonl(prompts / "univ-requests.jsonl") if r["custom_id"] == "univ/scene_0000/ped_005")
    assert "9.61" in univ["body"]["messages"][1]["content"].split("\n")[-1]


def test_pixel_splits(store_of, mirror, cli, tmp_path: Path) -> None:
    store = store_of("sdd-trajnet")
    out = tmp_path / "trajnet"
    result = cli("zero-shot", "prompts", "--store", store, "--split", "trajnet", "--out", out)
    assert "sdd: 1,999 windows, 2,829 pedestrians (px)" in result.stdout
    first = read_jsonl(out / "sdd-targets.jsonl")[0]
    assert first["units"] == "px" and first["obs"][:2] == [[1539.5, 578.0], [1484.5, 576.0]]
    request = read_jsonl(out / "sdd-requests.jsonl")[0]
    coords = "[" + ", ".join(f"({x:.2f}, {y:.2f})" for x, y in first["obs"]) + "]"
    assert coords.startswith("[(1539.50, 578.00), (1484.50, 576.00), ") and request["body"]["messages"][1]["content"].endswith("\n" + coords)
    # GCS (pixels too) on its first 300 pedestrian files: all 12,684 make 283,036 conversations (~25 s to write)
    root = mirror("gcs/H.json", "gcs/reference.jpg", *(f"gcs/Annotation/{i:06d}.txt" for i in range(1, 301)))
    cli("ingest", "--data", root, "--out", tmp_path / "gcs-store", "gcs")
    result = cli("zero-shot", "prompts", "--store", tmp_path / "gcs-store", "--split", "gcs-time", "--out", tmp_path / "gcs")
    assert "gcs: 811 windows, 1,444 pedestrians (px)" in result.stdout
    target = read_jsonl(tmp_path / "gcs" / "gcs-targets.jsonl")[0]
    assert target["units"] == "px" and target["obs"][:2] == [[805.7679, 612.7679], [805.7637, 612.7637]]


def trajprep(*args: str, env: dict[str, str] | None = None) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "trajprep", *map(str, args)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        env={**os.environ, **(env or {})},
    )


def finish(proc: subprocess.Popen) -> tuple[int, str, str]:
    out, err = proc.communicate(timeout=60)
    return proc.returncode, out, err


def paced(request: FakeRequest) -> FakeResponse:
    return FakeResponse(valid_reply(request), delay_s=0.03)


def test_killed_run_resumes_without_repeating_or_losing(prompts: Path, tmp_path: Path) -> None:
    args = ("zero-shot", "run", "--prompts", prompts, "--folds", "eth", "--limit", "16", "--model", "fake", "--concurrency", "3", "--wait-scale", "0")
    with FakeChatServer(paced) as server:
        code, _, err = finish(trajprep(*args, "--endpoint", server.url, "--out", tmp_path / "whole"))
        assert code == 0, err
        assert server.count == 16 * 4
        server.reset()
        proc = trajprep(*args, "--endpoint", server.url, "--out", tmp_path / "killed")
        dump = tmp_path / "killed" / "dump.jsonl"
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and (not dump.exists() or dump.read_text().count("\n") < 5):
            time.sleep(0.01)
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
        finished = {json.loads(line)["custom_id"] for line in dump.read_text().splitlines() if line.endswith("}")}
        assert 5 <= len(finished) < 16
        server.reset()
        code, out, err = finish(trajprep(*args, "--endpoint", server.url, "--out", tmp_path / "killed"))
        assert code == 0, err
        asked = {r.coords for r in server.requests}
    targets = {t["custom_id"]: t for t in read_jsonl(prompts / "eth-targets.jsonl")}
    redone = {cid for cid, t in targets.items() if "[" + ", ".join(f"({x:.2f}, {y:.2f})" for x, y in t["obs"]) + "]" in asked}
    assert not redone & finished                      # nothing finished was asked again
    assert f"{len(finished)} pedestrians already in the dump, {16 - len(finished)} to run" in err
    whole = sorted((tmp_path / "whole" / "dump.jsonl").read_text().splitlines())
    assert sorted(dump.read_text().splitlines()) == whole      # the same records, none twice, none lost


def test_api_key_only_from_the_environment(prompts: Path, tmp_path: Path, cli) -> None:
    secret = "sk-cli-secret-0123456789"
    with FakeChatServer(api_key=secret) as server:
        result = cli("zero-shot", "run", "--prompts", prompts, "--folds", "eth", "--limit", "2", "--endpoint", server.url,
                     "--model", "fake", "--api-key-env", "ZERO_KEY", "--out", tmp_path / "run", env={"ZERO_KEY": secret})
        assert {r.authorization for r in server.requests} == {f"Bearer {secret}"}
    assert "2 conversations finished (0 given up), 8 requests" in result.stdout
    for text in (result.stdout, result.stderr, *(p.read_text() for p in (tmp_path / "run").iterdir() if p.is_file())):
        assert secret not in text
    # the key itself where the variable's name belongs: refused, and not echoed
    bad = cli("zero-shot", "run", "--prompts", prompts, "--endpoint", "http://127.0.0.1:9/v1", "--model", "m",
              "--api-key-env", secret, "--out", tmp_path / "run2", check=False)
    assert bad.returncode == 2 and "NAME of an environment variable" in bad.stderr and secret not in bad.stderr + bad.stdout


def test_unreachable_endpoint_fails_in_one_line(prompts: Path, tmp_path: Path, cli) -> None:
    """A wrong port: one line saying to check --endpoint, at once (the default waits and retries
    would take minutes), and nothing that blocks the corrected command."""
    with FakeChatServer() as server:
        url = server.url
    started = time.monotonic()
    result = cli("zero-shot", "run", "--prompts", prompts, "--folds", "eth", "--limit", "3", "--endpoint", url, "--model", "m",
                 "--out", tmp_path / "run", check=False)
    assert result.returncode == 2 and time.monotonic() - started < 5 + 5   # 5 s from the failing call; ~3 s to start Python
    (line,) = result.stderr.strip().splitlines()[-1:]
    assert line.startswith("error: ") and "cannot reach the server" in line and "check --endpoint" in line
    with FakeChatServer() as server:
        fixed = cli("zero-shot", "run", "--prompts", prompts, "--folds", "eth", "--limit", "3", "--endpoint", server.url, "--model", "m2",
                    "--out", tmp_path / "run", "--no-progress")
    assert "3 conversations finished (0 given up), 12 requests" in fixed.stdout and "verdicts: 12 valid" in fixed.stdout


def gave_up_in_turn_3(first_of: set[str]):
    """Valid replies, except that the pedestrians whose first observed point is in ``first_of``
    never answer turn 3 well (so they end with 10 samples)."""

    def script(request: FakeRequest) -> FakeResponse:
        if request.turn == 3 and request.coords.split("), ")[0] + ")" in first_of:
            return FakeResponse("I cannot do that.")
        return FakeResponse(valid_reply(request))

    return script


@pytest.fixture(scope="module")
def scored_run(prompts: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """40 eth pedestrians: all complete but the 3rd and the 7th (given up in turn 3)."""
    targets = read_jsonl(prompts / "eth-targets.jsonl")
    firsts = {f"[({t['obs'][0][0]:.2f}, {t['obs'][0][1]:.2f})" for t in (targets[2], targets[6])}
    out = tmp_path_factory.mktemp("scored") / "run"
    with FakeChatServer(gave_up_in_turn_3(firsts)) as server:
        code, _, err = finish(trajprep("zero-shot", "run", "--prompts", prompts, "--folds", "eth", "--limit", "40", "--endpoint", server.url,
                                       "--model", "fake-llm", "--wait-scale", "0", "--out", out))
    assert code == 0, err
    return out


def baseline_scores(records: list[dict]) -> dict[str, tuple[float, float]]:
    obs = np.array([r["obs"] for r in records])
    gt = np.array([r["pred"] for r in records])
    out = {}
    for name, method in (("stop", stop), ("linear", linear), ("kalman", kalman)):
        err = np.linalg.norm(method(obs) - gt, axis=-1)
        out[name] = (err.mean(axis=1).mean(), err[:, -1].mean())
    return out


def reference_score(records: list[dict]) -> tuple[float, float]:
    """The reference scorer's arithmetic: per pedestrian min over samples of the mean / last error."""
    samples = np.array([r["samples"] for r in records])
    gt = np.array([r["pred"] for r in records])
    temp = np.linalg.norm(samples - gt[:, None], axis=-1)
    return float(temp.mean(axis=-1).min(axis=-1).mean()), float(temp[..., -1].min(axis=-1).mean())


def test_eval_scores_complete_pedestrians_beside_baselines(scored_run: Path, cli, tmp_path: Path) -> None:
    records = read_jsonl(scored_run / "dump.jsonl")
    assert len(records) == 40 and sorted(len(r["samples"]) for r in records)[:3] == [10, 10, 20]
    result = cli("eval", "zero-shot", scored_run, "--json", tmp_path / "report.json")
    report = json.loads((tmp_path / "report.json").read_text())
    counts = report["counts"]["eth"]
    assert counts == {"pedestrians": 40, "complete": 38, "incomplete": 2, "scored": 38, "missing": 324}
    assert "eth: 40 pedestrians, 38 complete, 2 incomplete, 324 not in the dump; 38 scored" in result.stdout
    # the verdicts of the dump's calls, and rejected replies from rejected.jsonl (5 kept per pedestrian)
    assert "verdicts (40 pedestrians, 196 calls): 40 invalid_shape, 156 valid" in result.stdout
    assert "  invalid_shape: 40 (10 kept in rejected.jsonl), e.g." in result.stdout
    assert result.stdout.count("turn 3 call ") == 2 and "T=0.7 (17 chars, finish_reason stop): 'I cannot do that.'" in result.stdout
    methods = report["table"]["methods"]
    complete = [r for r in records if len(r["samples"]) == 20]
    ade, fde = reference_score(complete)
    assert methods["fake-llm (best of 20)"]["eth"] == pytest.approx({"ade": ade, "fde": fde}, rel=1e-12)
    for name, (b_ade, b_fde) in baseline_scores(complete).items():
        assert methods[name]["eth"] == pytest.approx({"ade": b_ade, "fde": b_fde}, rel=1e-12)
    # every pedestrian, on the samples it has
    every = json.loads(cli("eval", "zero-shot", scored_run / "dump.jsonl", "--include-incomplete", "--json", tmp_path / "all.json").stdout and (tmp_path / "all.json").read_text())
    assert every["counts"]["eth"]["scored"] == 40
    samples_ade = []
    for r in records:
        err = np.linalg.norm(np.array(r["samples"]) - np.array(r["pred"])[None], axis=-1)
        samples_ade.append(err.mean(axis=1).min())
    assert every["table"]["methods"]["fake-llm (best of 20)"]["eth"]["ade"] == pytest.approx(np.mean(samples_ade), rel=1e-12)
    assert every["table"]["methods"]["linear"]["eth"]["ade"] == pytest.approx(baseline_scores(records)["linear"][0], rel=1e-12)


def test_damaged_dump_line_is_named(scored_run: Path, cli, tmp_path: Path) -> None:
    """A dump line whose sample digit changed (still valid JSON) fails its line_sha256: `eval
    zero-shot` names the file and line and says how to recover (exit 2); 8 bytes overwritten at three
    offsets are named by line too — never a score from damaged samples."""
    import shutil

    from test_integrity import FEW_OFFSETS, damage

    run = tmp_path / "run"
    shutil.copytree(scored_run, run)
    lines = (run / "dump.jsonl").read_bytes().splitlines(keepends=True)
    record = json.loads(lines[4])
    assert "line_sha256" in record
    at = lines[4].index(b'"samples": [[[') + len(b'"samples": [[[')
    digit = lines[4][at:at + 1]
    assert digit.isdigit()
    lines[4] = lines[4][:at] + (b"1" if digit != b"1" else b"2") + lines[4][at + 1:]
    (run / "dump.jsonl").write_bytes(b"".join(lines))
    proc = cli("eval", "zero-shot", run, check=False)
    assert proc.returncode == 2 and proc.stderr.strip().splitlines() == [
        f"error: {run / 'dump.jsonl'}:5: damaged (the line does not match its line_sha256); remove that line: "
        "a resumed `trajprep zero-shot run` with the same --out asks that pedestrian again"
    ], proc.stderr
    pristine = (scored_run / "dump.jsonl").read_bytes()
    for percent in FEW_OFFSETS:
        (run / "dump.jsonl").write_bytes(pristine)
        damage(run / "dump.jsonl", percent)
        proc = cli("eval", "zero-shot", run, check=False)
        assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1, proc.stderr
        assert proc.stderr.startswith(f"error: {run / 'dump.jsonl'}:") and "bug" not in proc.stderr


def test_reference_dump_round_trip(scored_run: Path, cli, tmp_path: Path) -> None:
    result = cli("zero-shot", "export-dump", scored_run, "--out", tmp_path / "ref")
    path = tmp_path / "ref" / "eth_chatgpt_api_dump.json"
    ref = json.loads(path.read_text())
    records = read_jsonl(scored_run / "dump.jsonl")
    assert set(ref) == {"dataset", "llm_model", "prompt_template", "obs_len", "pred_len", "data"}
    assert (ref["dataset"], ref["llm_model"], ref["obs_len"], ref["pred_len"]) == ("eth", "fake-llm", 8, 12)
    assert ref["prompt_template"][1:] == ["Give me 5 more results other than the above methods."] * 3
    scenes = {r["scene"] for r in records}
    assert list(ref["data"]) == [f"scene_{s:04d}" for s in sorted(scenes)] and f"{len(scenes)} scenes, 40 pedestrians" in result.stdout
    scene = ref["data"]["scene_0000"]
    assert set(scene) == {"id", "num_ped", "obs_traj", "pred_traj", "non_linear_ped", "llm_output", "llm_processed"}
    assert scene["num_ped"] == len(scene["llm_processed"]) and len(scene["llm_output"][0]) == 4
    # back again: the same pedestrians, replies, samples and truth
    cli("zero-shot", "import-dump", path, "--out", tmp_path / "back")
    again = {r["custom_id"]: r for r in read_jsonl(tmp_path / "back" / "dump.jsonl")}
    for r in records:
        a = again[r["custom_id"]]
        for key in ("fold", "scene", "ped", "num_ped", "obs", "pred", "non_linear", "replies", "samples", "status", "model"):
            assert a[key] == r[key], key
    ours = json.loads(cli("eval", "zero-shot", scored_run, "--json", tmp_path / "a.json").stdout and (tmp_path / "a.json").read_text())
    theirs = json.loads(cli("eval", "zero-shot", tmp_path / "back", "--json", tmp_path / "b.json").stdout and (tmp_path / "b.json").read_text())
    assert ours["table"]["methods"] == theirs["table"]["methods"]
    # a file that exists is not replaced unless asked
    again_out = cli("zero-shot", "export-dump", scored_run, "--out", tmp_path / "ref", check=False)
    assert again_out.returncode == 2 and "exists" in again_out.stderr


def reference_scorer(path: Path) -> tuple[float, float, int]:
    """``compute_ade_fde_from_dump.py``'s checks and arithmetic, on a reference dump file."""
    dump = json.loads(path.read_text())
    ade_list, fde_list = [], []
    for scene in dump["data"].values():
        num_ped, processed = scene["num_ped"], scene["llm_processed"]
        assert num_ped == len(scene["obs_traj"]) == len(scene["pred_traj"]) == len(scene["non_linear_ped"]) == len(processed)
        assert all(len(processed[i]) == 20 for i in range(num_ped))
        assert all(len(processed[i][j]) == dump["pred_len"] for i in range(num_ped) for j in range(20))
        temp = np.linalg.norm(np.array(processed) - np.array(scene["pred_traj"])[:, None, :, :], axis=-1)
        ade_list.extend(temp.mean(axis=-1).min(axis=-1))
        fde_list.extend(temp[..., -1].min(axis=-1))
    return float(np.mean(ade_list)), float(np.mean(fde_list)), len(ade_list)


def test_reference_scorer_reads_the_export(scored_run: Path, cli, tmp_path: Path) -> None:
    cli("zero-shot", "export-dump", scored_run, "--out", tmp_path / "all")
    with pytest.raises(AssertionError):   # the reference refuses a dump with an incomplete pedestrian
        reference_scorer(tmp_path / "all" / "eth_chatgpt_api_dump.json")
    complete = tmp_path / "complete.jsonl"
    complete.write_text("".join(line + "\n" for line in (scored_run / "dump.jsonl").read_text().splitlines() if len(json.loads(line)["samples"]) == 20))
    cli("zero-shot", "export-dump", complete, "--out", tmp_path / "ref")
    ade, fde, peds = reference_scorer(tmp_path / "ref" / "eth_chatgpt_api_dump.json")
    cli("zero-shot", "import-dump", tmp_path / "ref" / "eth_chatgpt_api_dump.json", "--out", tmp_path / "back")
    cli("eval", "zero-shot", tmp_path / "back", "--json", tmp_path / "r.json")
    report = json.loads((tmp_path / "r.json").read_text())
    assert report["counts"]["eth"]["scored"] == peds and 30 <= peds < 38   # scenes of the two given up are left out
    assert report["table"]["methods"]["fake-llm (best of 20)"]["eth"] == pytest.approx({"ade": ade, "fde": fde}, rel=1e-12)


def test_export_leaves_out_unfinished_scenes(tmp_path: Path, cli, scored_run: Path) -> None:
    lines = (scored_run / "dump.jsonl").read_text().splitlines()
    records = [json.loads(line) for line in lines]
    multi = next(r for r in records if r["num_ped"] > 1)
    partial = tmp_path / "partial.jsonl"
    partial.write_text("".join(line + "\n" for line, r in zip(lines, records) if r["custom_id"] != multi["custom_id"]))
    result = cli("zero-shot", "export-dump", partial, "--out", tmp_path / "ref")
    assert "(1 scenes left out: some pedestrian not in the dump)" in result.stdout
    ref = json.loads((tmp_path / "ref" / "eth_chatgpt_api_dump.json").read_text())
    assert f"scene_{multi['scene']:04d}" not in ref["data"]


def test_import_reference_fragments_and_errors(tmp_path: Path, cli) -> None:
    rng = np.random.default_rng(0)

    def fragment(scene: int, samples: list[int]) -> dict:
        n = len(samples)
        return {
            "dataset": "hotel", "llm_model": "gpt-4-0314", "prompt_template": [], "obs_len": 8, "pred_len": 12,
            "data": {f"scene_{scene:04d}": {
                "id": scene, "num_ped": n, "obs_traj": rng.normal(size=(n, 8, 2)).round(4).tolist(),
                "pred_traj": rng.normal(size=(n, 12, 2)).round(4).tolist(), "non_linear_ped": [1.0] * n,
                "llm_output": [["r1", "r2", "r3", "r4"]] * n,
                "llm_processed": [rng.normal(size=(k, 12, 2)).round(2).tolist() for k in samples],
            }},
        }

    files = []
    for scene, samples in ((0, [20, 20]), (1, [20]), (2, [15, 20, 20])):
        files.append(tmp_path / f"hotel_chatgpt_api_dump_{scene:04d}.json")
        files[-1].write_text(json.dumps(fragment(scene, samples)))
    result = cli("zero-shot", "import-dump", *files, "--out", tmp_path / "run")
    assert "6 pedestrians (5 complete) in 1 fold(s), model gpt-4-0314" in result.stdout
    report = cli("eval", "zero-shot", tmp_path / "run", "--methods", "")
    assert "hotel: 6 pedestrians, 5 complete, 1 incomplete, 0 not in the dump; 5 scored" in report.stdout
    assert "gpt-4-0314 (best of 20)" in report.stdout
    # a scene twice, broken JSON, a missing field: one line naming the file and the place
    twice = cli("zero-shot", "import-dump", files[0], files[0], "--out", tmp_path / "x", check=False)
    assert twice.returncode == 2 and "scene already read from" in twice.stderr
    broken = tmp_path / "broken.json"
    broken.write_text('{\n  "dataset": "eth",\n  "data": {,}\n}\n')
    result = cli("zero-shot", "import-dump", broken, "--out", tmp_path / "y", check=False)
    assert result.returncode == 2 and f"{broken}:3: not JSON" in result.stderr
    bad = fragment(3, [20])
    del bad["data"]["scene_0003"]["pred_traj"]
    (tmp_path / "bad.json").write_text(json.dumps(bad))
    result = cli("zero-shot", "import-dump", tmp_path / "bad.json", "--out", tmp_path / "z", check=False)
    assert result.returncode == 2 and "data.scene_0003.pred_traj: needs one entry per pedestrian" in result.stderr


def test_prompts_refuses_a_foreign_directory(eth_ucy_store: Path, tmp_path: Path, cli) -> None:
    out = tmp_path / "mine"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    result = cli("zero-shot", "prompts", "--store", eth_ucy_store, "--folds", "eth", "--out", out, check=False)
    assert result.returncode == 2 and "not a trajprep zero-shot prompts directory" in result.stderr
    assert (out / "keep.txt").read_text() == "mine" and sorted(p.name for p in out.iterdir()) == ["keep.txt"]
    bad = cli("zero-shot", "prompts", "--store", eth_ucy_store, "--folds", "nowhere", "--out", tmp_path / "p", check=False)
    assert bad.returncode == 2 and "no fold 'nowhere'" in bad.stderr


def test_prompts_of_other_folds_are_kept_and_pruned_only_on_request(eth_ucy_store: Path, tmp_path: Path, cli) -> None:
    """Issue #31's one rule for `zero-shot prompts`: prompts of another fold written into the same
    --out stay byte for byte and in the manifest (a note counts them); --prune removes exactly their
    files, each printed, and their manifest entry; a file trajprep did not write (beside them, or at a
    name a fold would take) is never removed or overwritten; another split is refused unless --prune."""
    out = tmp_path / "prompts"
    base = ("zero-shot", "prompts", "--store", eth_ucy_store, "--out", out)
    cli(*base, "--folds", "eth")
    eth = {n: (out / n).read_bytes() for n in ("eth-requests.jsonl", "eth-targets.jsonl")}
    (out / "notes.txt").write_text("mine")
    proc = cli(*base, "--folds", "hotel")
    assert "note: kept 2 files of other selections" in proc.stderr and "removed" not in proc.stdout
    assert "445 windows, 1,197 pedestrians" in proc.stdout and "1,197 conversations in 1 fold(s)" in proc.stdout
    assert {n: (out / n).read_bytes() for n in eth} == eth
    manifest = json.loads((out / "manifest.json").read_text())
    assert list(manifest["folds"]) == ["eth", "hotel"] and manifest["folds"]["eth"]["pedestrians"] == 364
    assert [len(list(p)) for p in (read_jsonl(out / "eth-targets.jsonl"),)] == [364]
    again = cli(*base, "--folds", "hotel")  # the same selection again: nothing of another is touched
    assert "note: kept 2 files" in again.stderr and {n: (out / n).read_bytes() for n in eth} == eth
    examples = Path(__file__).resolve().parents[1] / "docs" / "examples"
    cli("ingest", "--spec", examples / "walk.toml", "--data", examples, "--out", tmp_path / "walk-store")
    refused = cli("zero-shot", "prompts", "--store", tmp_path / "walk-store", "--split", "walk-time", "--out", out, check=False)
    assert refused.returncode == 2 and "holds prompts of split 'leave-one-out'" in refused.stderr and "--prune" in refused.stderr
    assert {n: (out / n).read_bytes() for n in eth} == eth
    proc = cli(*base, "--folds", "hotel", "--prune")
    removed = [line for line in proc.stdout.splitlines() if line.startswith("removed ")]
    assert removed == [f"removed {out / 'eth-requests.jsonl'}", f"removed {out / 'eth-targets.jsonl'}"] and "note: kept" not in proc.stderr
    assert sorted(p.name for p in out.iterdir()) == ["hotel-requests.jsonl", "hotel-targets.jsonl", "manifest.json", "notes.txt"]
    assert list(json.loads((out / "manifest.json").read_text())["folds"]) == ["hotel"] and (out / "notes.txt").read_text() == "mine"
    (out / "eth-targets.jsonl").write_text("mine too")  # at a name the eth fold would take, but not trajprep's
    proc = cli(*base, "--folds", "eth", check=False)
    assert proc.returncode == 2 and "eth-targets.jsonl: exists and was not written by trajprep" in proc.stderr
    assert (out / "eth-targets.jsonl").read_text() == "mine too" and not (out / "eth-requests.jsonl").exists()


def test_run_keeps_other_folds_in_the_dump_and_prunes_only_on_request(prompts: Path, tmp_path: Path, cli) -> None:
    """Issue #31's one rule for `zero-shot run`: a run of other folds into the same --out keeps the
    earlier pedestrians' dump lines byte for byte (a note counts them); --prune removes exactly
    those lines (the count of each fold printed) and narrows run.json to this run's folds; a file
    trajprep did not write in the run directory is never touched."""
    out = tmp_path / "run"
    with FakeChatServer() as server:
        base = ("zero-shot", "run", "--prompts", prompts, "--endpoint", server.url, "--model", "fake", "--wait-scale", "0", "--out", out, "--quiet")
        cli(*base, "--folds", "eth", "--limit", "3")
        eth = (out / "dump.jsonl").read_bytes()
        (out / "notes.txt").write_text("mine")
        proc = cli(*base, "--folds", "hotel", "--limit", "2")
        assert "note: kept 3 pedestrians of other selections" in proc.stderr and "fold eth;" in proc.stderr and "removed" not in proc.stdout
        dump = (out / "dump.jsonl").read_bytes()
        assert dump.startswith(eth) and dump.count(b"\n") == 5
        assert json.loads((out / "run.json").read_text())["folds"] == {"eth": 364, "hotel": 1197}
        proc = cli(*base, "--folds", "hotel", "--limit", "2", "--prune")
    assert "removed 3 pedestrians of fold eth from " + str(out / "dump.jsonl") in proc.stdout and "note: kept" not in proc.stderr
    assert (out / "dump.jsonl").read_bytes() == dump[len(eth):]
    assert json.loads((out / "run.json").read_text())["folds"] == {"hotel": 1197} and (out / "notes.txt").read_text() == "mine"


def test_prompts_files_changed_by_hand_are_neither_replaced_nor_pruned(eth_ucy_store: Path, tmp_path: Path, cli) -> None:
    """The manifest records the sha256 of every prompts file trajprep wrote: a listed file the user
    has since changed is not overwritten by writing its fold again, nor removed by --prune (exit 2,
    the file named, nothing else touched); unchanged, both go ahead."""
    out = tmp_path / "prompts"
    base = ("zero-shot", "prompts", "--store", eth_ucy_store, "--out", out)
    cli(*base, "--folds", "eth")
    cli(*base, "--folds", "hotel")
    manifest = json.loads((out / "manifest.json").read_text())
    assert set(manifest["folds"]["eth"]["sha256"]) == {"eth-requests.jsonl", "eth-targets.jsonl"}
    (out / "eth-targets.jsonl").write_text("edited by hand\n")
    hotel = (out / "hotel-targets.jsonl").read_bytes()
    for args in (("--folds", "eth"), ("--folds", "hotel", "--prune")):
        proc = cli(*base, *args, check=False)
        assert proc.returncode == 2 and "eth-targets.jsonl: changed since trajprep wrote it" in proc.stderr, proc.stderr
        assert (out / "eth-targets.jsonl").read_text() == "edited by hand\n" and (out / "hotel-targets.jsonl").read_bytes() == hotel
        assert json.loads((out / "manifest.json").read_text()) == manifest
    (out / "eth-targets.jsonl").unlink()  # moved away: the fold is written again
    cli(*base, "--folds", "eth")
    assert (out / "eth-targets.jsonl").read_bytes() != b"" and len(json.loads((out / "manifest.json").read_text())["folds"]) == 2
