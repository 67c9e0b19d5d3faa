"""The command line fails loudly and loses nothing: a dead, wrong or non-LLM endpoint stops run, sweep and
probe before any trial (exit 3); every bad input exits 2 naming its value and range and writes nothing; a
run stopped by its circuit breaker, Ctrl-C or SIGTERM keeps its decision log and the counts so far."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys

import pytest
from typer.testing import CliRunner

from llm_server import LLM_EXPERIMENT, FaultPlan, LoopbackLLMServer, NonLLMServer, closed_port_url
from llmforage.cli import app
from needs import interruptible, need_module, stop_when

runner = CliRunner()

LLM = ("run", "--policy", "llm", "--backend", "openai-compatible", "--model", "m")
SHORT = ("--robots", "4", "--arena", "6", "--trials", "2", "--seed", "5")


def invoke(*args: str):
    return runner.invoke(app, list(args), catch_exceptions=False)


# -- a dead, wrong or non-LLM endpoint, from run, sweep and probe -----------------------------------------
def endpoint_command(command: str, url: str, tmp_path) -> list[str]:
    if command == "run":
        return [*LLM, "--base-url", url, *SHORT, "--duration", "60", "--decisions", str(tmp_path / "d.jsonl")]
    if command == "probe":
        return [
            "probe",
            "--backend",
            "openai-compatible",
            "--model",
            "m",
            "--base-url",
            url,
            "--samples",
            "2",
        ]
    experiment = tmp_path / "exp.toml"
    experiment.write_text(LLM_EXPERIMENT.format(url=url))
    return ["sweep", str(experiment), "--store", str(tmp_path / "runs" / "s.sqlite"), "--executor", "inline"]


@pytest.mark.parametrize("command", ["run", "sweep", "probe"])
@pytest.mark.parametrize(
    ("endpoint", "code", "needle"),
    [
        ("closed port", 3, "cannot connect to http://127.0.0.1:"),
        ("html server", 3, "is not an OpenAI-compatible API"),
        ("404 server", 3, "answered HTTP 404: not an OpenAI-compatible endpoint"),
        ("not a url", 2, "'not a url': not an http:// or https:// URL"),
        ("ftp", 2, "'ftp://example.org/v1': not an http:// or https:// URL"),
        ("bad host", 2, "'256.256.256.256' is not a valid IP address or host name"),
    ],
)
def test_a_dead_wrong_or_non_llm_endpoint_stops_before_any_trial(command, endpoint, code, needle, tmp_path):
    urls = {"not a url": "not a url", "ftp": "ftp://example.org/v1", "bad host": "http://256.256.256.256/v1"}
    kind = {"html server": "html", "404 server": "404"}.get(endpoint)
    server = NonLLMServer(kind) if kind else None
    with server or LoopbackLLMServer(max_seconds=5):  # a placeholder context where no server is needed
        url = server.base_url if server else urls.get(endpoint) or closed_port_url()
        argv = endpoint_command(command, url, tmp_path)
        before = set(tmp_path.rglob("*"))
        res = invoke(*argv)
    assert res.exit_code == code, res.output
    assert needle in res.stderr and res.stdout == ""
    assert ("LLM endpoint:" in res.stderr) == (code == 3)
    assert set(tmp_path.rglob("*")) == before  # no decision log, no store, no runs/ folder
    if server is not None:
        assert server.hits == 1  # one preflight request, then it stopped


# -- every bad input: exit 2, the value and its range named, nothing written ------------------------------
GOOD_RECORD = {
    "trial": 0, "robot": 0, "seed": 5, "decision_index": 0, "sim_time": 10.0,
    "event": "POST_DEPOSIT_DECISION", "robot_id": "tb0_0", "prompt_version": "v1", "prompt": "{}",
    "raw_answer": None, "action": "UNINFORMED_SEARCH", "rationale": "", "fallback": None,
    "infeasible": False, "latency_s": 0.1, "wait_s": 6.6, "pheromone": -1, "tokens_in": 1,
    "tokens_out": 1, "backend": "x", "model": "m", "error": None, "cached": False,
}  # fmt: skip


def write_inputs(folder) -> None:
    def log(name: str, *rows, raw: str | None = None) -> None:
        text = raw if raw is not None else "".join(json.dumps(r) + "\n" for r in rows)
        (folder / name).write_text(text)

    log("empty.jsonl", raw="")
    log("truncated.jsonl", raw=json.dumps(GOOD_RECORD) + "\n" + json.dumps(GOOD_RECORD)[:60])
    log("schema.jsonl", {"robot": 1, "colour": "red"})
    (folder / "binary.jsonl").write_bytes(bytes(range(256)) * 8)
    log("action.jsonl", {**GOOD_RECORD, "action": "TELEPORT"})
    log("numbers.jsonl", {**GOOD_RECORD, "wait_s": "soon"})
    log("negative.jsonl", {**GOOD_RECORD, "wait_s": -2.0})
    log("missing.jsonl", {k: v for k, v in GOOD_RECORD.items() if k != "event"})
    log("other_seed.jsonl", {**GOOD_RECORD, "seed": 999})
    (folder / "binary.toml").write_bytes(bytes(range(256)) * 8)
    (folder / "huge_seed.toml").write_text(f"[trial]\nseed = {2**63}\n")
    (folder / "not_a_checkpoint.pkl").write_text("not a pickle")
    (folder / "blocker").write_text("a file where a folder would have to be")


REPLAY = ("run", "--policy", "replay", "--trials", "1", "--duration", "30", "--seed", "5", "--replay")
BAD_INPUTS = [
    ([*REPLAY, "empty.jsonl"], "--replay empty.jsonl: holds no decision records"),
    ([*REPLAY, "truncated.jsonl"], "truncated.jsonl:2: not a decision record"),
    ([*REPLAY, "schema.jsonl"], "unknown fields ['colour']"),
    ([*REPLAY, "binary.jsonl"], "not a decision log (not UTF-8 text)"),
    ([*REPLAY, "action.jsonl"], "action = 'TELEPORT'; allowed one of USE_SITE_FIDELITY"),
    ([*REPLAY, "numbers.jsonl"], "wait_s = 'soon'; allowed a finite number of seconds >= 0"),
    ([*REPLAY, "negative.jsonl"], "wait_s = -2.0; allowed a finite number of seconds >= 0"),
    ([*REPLAY, "missing.jsonl"], "lacks fields ['event']"),
    ([*REPLAY, "other_seed.jsonl"], "holds decisions of trial seeds 999, none of this run's (5..5)"),
    ([*REPLAY, "nowhere.jsonl"], "--replay nowhere.jsonl: no such file"),
    (["run", "--policy", "replay"], "--policy replay needs --replay"),
    (["run", "--policy", "llm", "--timeout", "0"], "--timeout = 0; allowed (0, 3600] s"),
    (["run", "--policy", "llm", "--timeout", "-1"], "--timeout = -1; allowed (0, 3600] s"),
    (["run", "--policy", "llm", "--timeout", "nan"], "--timeout = nan; allowed (0, 3600] s"),
    (["run", "--policy", "llm", "--timeout", "inf"], "--timeout = inf; allowed (0, 3600] s"),
    (["run", "--policy", "llm", "--concurrency", "-2"], "--concurrency = -2; allowed [1, 4096]"),
    (["run", "--policy", "llm", "--concurrency", "0"], "--concurrency = 0; allowed [1, 4096]"),
    (["run", "--policy", "llm", "--max-failure-rate", "1.5"], "--max-failure-rate = 1.5; allowed [0, 1]"),
    ([*LLM, "--response-format", "yaml"], "--response-format = 'yaml'; allowed: auto, json_schema"),
    (["run", "--policy", "llm", "--response-format", "text"], "only the openai-compatible backend"),
    (["run", "--policy", "llm", "--base-url", "http://h/v1"], "the embedded backend runs in-process"),
    ([*LLM, "--base-url", "not a url"], "--base-url = 'not a url': not an http:// or https:// URL"),
    (["run", "--config", "binary.toml"], "binary.toml: not a TOML text file (not UTF-8 text)"),
    (["run", "--config", "huge_seed.toml"], "trial.seed"),
    (["run", "--trials", "1000000"], "--trials = 1000000; allowed [1, 10000]"),
    (["run", "--trials", "0"], "--trials = 0; allowed [1, 10000]"),
    (["run", "--seed", "-1"], "--seed = -1; allowed [0, 2^62"),
    (["run", "--seed", str(2**62), "--trials", "2"], f"--seed = {2**62}; allowed [0, 2^62 - 1 (the last"),
    (["run", "--seed", str(2**64)], f"--seed = {2**64}; allowed [0, 2^62"),
    (["run", "--record", "blocker/run.npz"], "--record blocker/run.npz: cannot write under"),
    (["run", "--record", "run.txt"], "--record run.txt: a trajectory must be a .npz file"),
    (["run", "--record", "run.npz", "--record-every", "0"], "--record-every = 0; allowed [1, 1000000]"),
    (["run", "--decisions", "blocker/d.jsonl"], "--decisions blocker/d.jsonl: cannot write under"),
    (["run", "--decisions", "."], "--decisions .: is a folder, not a file"),
    (["layout", "--seed", "-1"], "--seed = -1; allowed [0, 2^62]"),
    (["layout", "--out", "blocker/l.png"], "--out blocker/l.png: cannot write under"),
    (["demo", "--seed", "-1"], "--seed = -1; allowed [0, 2^62"),
    (["demo", "--trials", "0"], "--trials = 0; allowed [1, 1000]"),
    (["demo", "--duration", "0"], "--duration = 0; allowed (0, 100000] s"),
    (["demo", "--out", "blocker/demo"], "--out blocker/demo: cannot write under"),
    (["probe", "--samples", "0"], "--samples = 0; allowed [1, 10000]"),
    (["probe", "--threshold", "2"], "--threshold = 2; allowed [0, 1]"),
    (["probe", "--timeout", "0"], "--timeout = 0; allowed (0, 3600] s"),
    (["tune", "--resume"], "--resume needs --checkpoint FILE"),
    (["tune", "--resume", "--checkpoint", "not_a_checkpoint.pkl"], "not a readable GA checkpoint"),
    (["tune", "--per-config", "--workers", "0"], "--workers = 0; allowed [1, 4096]"),
    (["tune", "--out", "blocker/tuned"], "--out blocker/tuned: cannot write under"),
    (["tune", "--seed", "-3"], "--seed = -3; allowed [0, 2^62]"),
    (["sweep", "quick", "--workers", "0"], "--workers = 0; allowed [1, 4096]"),
    (["sweep", "quick", "--store", "blocker/s.sqlite"], "--store blocker/s.sqlite: cannot write under"),
    (["report", "binary.toml", "--out", "blocker/report"], "--out blocker/report: cannot write under"),
    (["export", "binary.toml", "--out", "blocker"], "--out blocker: is a file, not a folder"),
    # the checks every command shares: output folders probed before any work, ranges, the tick count
    (["teamsize", "--out", "blocker/ts", "--sizes", "4"], "--out blocker/ts: cannot write under"),
    (["teamsize", "--out", "blocker", "--sizes", "4"], "--out blocker: is a file, not a folder"),
    (["teamsize", "--trials", "0"], "--trials = 0; allowed [1, 1000]"),
    (["teamsize", "--seed", "-1"], "--seed = -1; allowed [0, 2^62"),
    (["teamsize", "--start", "middle"], "--start = 'middle'; allowed: nest, edge"),
    (["teamsize", "--sizes", "4", "--tick", "0.00001"], "--tick = 1e-05 s with --duration = 1800 s makes"),
    (["sweep", "quick", "--workers", "5000"], "--workers = 5000; allowed [1, 4096]"),
    (["animate", "rec.npz", "--out", "a.gif", "--fps", "0"], "--fps = 0; allowed [1, 60]"),
    (["animate", "rec.npz", "--out", "a.gif", "--fps", "nan"], "--fps = nan; allowed [1, 60]"),
    (["animate", "rec.npz", "--out", "a.gif", "--speed", "0"], "--speed = 0; allowed (0, 100000]"),
    (["animate", "rec.npz", "--out", "blocker/a.gif"], "--out blocker/a.gif: cannot write under"),
    (["run", "--tick", "0.00001", "--duration", "600"],
     "--tick = 1e-05 s with --duration = 600 s makes 60,000,000 ticks per trial; allowed at most 10,000,000"),
    # options that make no sense for the chosen policy
    (["run", "--decisions", "d.jsonl"], "--decisions d.jsonl: --policy cpfa keeps no decision records"),
    (["run", "--policy", "rules", "--decisions", "d.jsonl"], "--policy rules keeps no decision records"),
    (["run", "--backend", "openai"], "--backend: --policy cpfa takes no --backend (only llm does)"),
    (["run", "--policy", "rules", "--latency", "none"], "--latency: --policy rules takes no --latency"),
    (["run", "--replay", "other_seed.jsonl"], "--replay: --policy cpfa takes no --replay (only replay"),
    (["run", "--policy", "replay", "--replay", "other_seed.jsonl", "--model", "m"], "takes no --model"),
    (["tune", "--checkpoint", "blocker/ga.ckpt"], "--checkpoint blocker/ga.ckpt: cannot write under"),
    (["tune", "--preset", "fast"], "--preset = 'fast'; allowed: paper"),
    (["tune", "--per-config", "--grid", "mine"], "--grid = 'mine'; allowed: paper"),
    (["tune", "--per-config", "--config", "huge_seed.toml"],
     "--config: --per-config tunes every cell of --grid paper; it takes no --config"),
    (["tune", "--per-config", "--robots", "8", "--arena", "6"], "it takes no --robots, --arena"),
]  # fmt: skip


@pytest.mark.parametrize(("args", "needle"), BAD_INPUTS, ids=[" ".join(a[-3:]) for a, _ in BAD_INPUTS])
def test_bad_input_exits_2_naming_the_value_and_writes_nothing(args, needle, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    write_inputs(tmp_path)
    before = {p: p.stat().st_mtime_ns for p in tmp_path.rglob("*")}
    res = invoke(*args)
    assert res.exit_code == 2, res.output
    assert needle in res.stderr, res.stderr
    assert res.stdout == ""
    assert {p: p.stat().st_mtime_ns for p in tmp_path.rglob("*")} == before


def test_a_config_files_trial_seed_is_the_base_seed(tmp_path):
    config = tmp_path / "seeded.toml"
    config.write_text("[trial]\nseed = 77\nrobots = 3\n")
    res = invoke("run", "--config", str(config), "--trials", "2", "--duration", "20", "--json")
    data = json.loads(res.stdout)
    assert data["base_seed"] == 77 and [t["seed"] for t in data["trials"]] == [77, 78]
    assert data["config"]["trial"]["seed"] is None  # a base seed, not a field of every trial
    again = json.loads(invoke("run", "--seed", "77", "--trials", "2", "--duration", "20", "--json",
                              "--robots", "3").stdout)  # fmt: skip
    assert [t["deposited"] for t in again["trials"]] == [t["deposited"] for t in data["trials"]]
    override = invoke(
        "run", "--config", str(config), "--seed", "3", "--trials", "1", "--duration", "20", "--json"
    )
    assert json.loads(override.stdout)["base_seed"] == 3


# -- stopped runs keep what they made ---------------------------------------------------------------------
def test_a_server_that_dies_mid_run_trips_the_breaker_exit_3_with_log_and_counts(tmp_path):
    log = tmp_path / "d.jsonl"
    with LoopbackLLMServer(max_requests=15) as server:
        res = invoke(*LLM, "--base-url", server.base_url, *SHORT, "--duration", "1200", "--timeout", "2",
                     "--decisions", str(log), "--json")  # fmt: skip
    assert res.exit_code == 3, res.output
    assert "circuit breaker" in res.stderr and f"decisions so far in {log}" in res.stderr
    data = json.loads(res.stdout)  # the counts so far are printed, marked interrupted
    assert data["interrupted"]["reason"] == "CircuitOpenError"
    assert data["interrupted"]["sim_time_reached_s"] < 1200
    records = [json.loads(line) for line in log.read_text().splitlines()]
    assert len(records) == data["llm"]["decisions"] and records[-1]["fallback"] == "transport"
    assert data["llm"]["circuit_breaker"].startswith("stops the run when more than 50% of the last 20")


def test_with_the_breaker_off_a_dead_server_is_fallbacks_and_exit_0(tmp_path):
    with LoopbackLLMServer(max_requests=15) as server:
        res = invoke(*LLM, "--base-url", server.base_url, *SHORT, "--duration", "300", "--timeout", "2",
                     "--max-failure-rate", "1", "--json")  # fmt: skip
    assert res.exit_code == 0, res.output
    llm = json.loads(res.stdout)["llm"]
    fallbacks = llm["fallbacks"]
    # the server answered the preflight and about 14 decisions (a few more may slip in as it stops)
    assert fallbacks["transport"] + fallbacks["timeout"] == llm["fallbacks_total"] >= llm["decisions"] - 17
    assert fallbacks["transport"] > 10 and llm["decisions"] > 30
    assert llm["circuit_breaker"] == "circuit breaker off (max failure rate 1)"


@pytest.mark.slow
@pytest.mark.parametrize(("sent", "code"), [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_ctrl_c_and_sigterm_keep_the_decision_log_and_the_counts_so_far(sent, code, tmp_path):
    log = tmp_path / "d.jsonl"
    with LoopbackLLMServer(FaultPlan(default="slow"), slow_seconds=0.2, max_seconds=120) as server:
        command = [sys.executable, "-m", "llmforage.cli", *LLM, "--base-url", server.base_url, *SHORT,
                   "--duration", "1200", "--decisions", str(log), "--json"]  # fmt: skip
        proc = subprocess.Popen(
            command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, preexec_fn=interruptible
        )
        stdout, stderr = stop_when(
            proc, lambda: log.exists() and len(log.read_text().splitlines()) >= 5, sent, "the run",
            wait_s=90, end_s=60,
        )  # fmt: skip
    assert proc.returncode == code, stderr
    data = json.loads(stdout)
    assert data["interrupted"]["reason"] == signal.Signals(sent).name
    records = [json.loads(line) for line in log.read_text().splitlines()]
    assert len(records) == data["llm"]["decisions"] >= 5
    assert all(r["fallback"] is None for r in records)  # every answer that came is kept, as it came


# -- printing user text and unknown prices ----------------------------------------------------------------
def test_a_model_name_is_printed_as_text_and_an_unknown_price_as_unknown(monkeypatch):
    monkeypatch.setenv("OPENAI_API_KEY", "sk-test-0000000000000000")
    with LoopbackLLMServer() as server:
        res = invoke("run", "--policy", "llm", "--backend", "openai", "--model", "evil[/]", "--base-url",
                     server.base_url, *SHORT, "--duration", "60")  # fmt: skip
    assert res.exit_code == 0, res.output
    printed, told = " ".join(res.stdout.split()), " ".join(res.stderr.split())  # as wrapped at 80 columns
    assert "LLM (openai evil[/], response format json_schema)" in printed
    assert "cost unknown (no price for 'evil[/]')" in printed
    assert "LLM endpoint http://127.0.0.1" in told and "structured output json_schema" in told


# -- end to end: llm, then replay; rules; demo ------------------------------------------------------------
def test_run_llm_then_replay_its_log_reproduces_it_and_rules_runs(tmp_path):
    log = tmp_path / "llm.jsonl"
    with LoopbackLLMServer() as server:
        llm = invoke(*LLM, "--base-url", server.base_url, *SHORT, "--duration", "300",
                     "--decisions", str(log), "--json")  # fmt: skip
    assert llm.exit_code == 0, llm.output
    recorded = json.loads(llm.stdout)
    assert recorded["llm"]["fallbacks_total"] == 0 and recorded["decision_log"] == str(log)
    assert recorded["llm"]["preflight"]["response_format"] == recorded["llm"]["response_format"]
    lines = log.read_text().splitlines()
    assert len(lines) == recorded["llm"]["decisions"] > 0
    # the server is gone: a replay asks nobody and repeats the run
    replay = invoke("run", "--policy", "replay", "--replay", str(log), *SHORT, "--duration", "300", "--json")
    assert replay.exit_code == 0, replay.output
    replayed = json.loads(replay.stdout)
    assert replayed["policy"] == "replay" and "llm" not in replayed
    assert [t["deposited"] for t in replayed["trials"]] == [t["deposited"] for t in recorded["trials"]]
    rules = invoke("run", "--policy", "rules", *SHORT, "--duration", "300", "--json")
    assert rules.exit_code == 0 and json.loads(rules.stdout)["policy"] == "rules"
    human = " ".join(invoke("run", "--policy", "rules", *SHORT, "--duration", "60").stdout.split())
    assert "rules on 4r-6m-64-powerlaw" in human and "deposited: mean" in human


@pytest.mark.slow
@pytest.mark.embedded
def test_demo_end_to_end_with_the_embedded_model(tmp_path):
    need_module("llama_cpp", "the demo's LLM-Foraging uses the embedded model")
    out = tmp_path / "demo"
    res = invoke("demo", "--out", str(out), "--trials", "1", "--duration", "180", "--seed", "3")
    assert res.exit_code == 0, res.output
    report = json.loads((out / "demo.json").read_text())
    assert set(report["policies"]) == {"llm", "cpfa", "rules"}
    assert report["llm"]["decisions"] > 0 and report["llm"]["backend"] == "embedded"
    for name in ("boxplot", "layout", "animation", "viewer", "trajectory"):
        assert os.path.getsize(report["files"][name]) > 0, name
    assert (out / "llm_decisions.jsonl").read_text().count("\n") == report["llm"]["decisions"]


def test_a_sweep_whose_endpoint_dies_stops_with_exit_3_and_records_the_task_as_failed(tmp_path):
    from llmforage.experiments.store import ResultsStore

    experiment = tmp_path / "exp.toml"
    store = tmp_path / "s.sqlite"
    with LoopbackLLMServer(max_requests=10) as server:
        experiment.write_text(
            LLM_EXPERIMENT.format(url=server.base_url).replace("duration = 60.0", "duration = 1200.0")
            + 'timeout = 2.0\nlatency = "fixed:6.6"\n'
        )
        res = invoke("sweep", str(experiment), "--store", str(store), "--executor", "inline")
    assert res.exit_code == 3, res.output
    told = " ".join(res.stderr.split())
    assert "circuit breaker" in told and "The sweep stopped" in told and "run it again" in told
    with ResultsStore.open_existing(store) as results:
        tasks = {t["policy"]: t for t in results.tasks()}
        assert tasks["GA-CPFA"]["status"] == "ok"
        assert tasks["LLM"]["status"] == "failed" and "CircuitOpenError" in tasks["LLM"]["error"]
        assert [r["policy"] for r in results.trial_rows()] == ["GA-CPFA"]  # no fallback trial stored as LLM


def test_paths_with_markup_characters_are_printed_as_they_are(tmp_path):
    odd = tmp_path / "odd[/]folder[bold]"
    experiment = tmp_path / "exp.toml"
    experiment.write_text(LLM_EXPERIMENT.split('[[policies]]\nname = "LLM"')[0])
    res = invoke("sweep", str(experiment), "--store", str(odd / "s.sqlite"), "--executor", "inline")
    assert res.exit_code == 0, res.output
    unwrapped = "".join(res.stdout.split())  # rich wraps long lines; the path has no spaces
    assert str(odd / "s.sqlite") in unwrapped
    traj = odd / "run.npz"
    run = invoke("run", *SHORT, "--duration", "20", "--record", str(traj))
    assert run.exit_code == 0 and traj.exists() and f"trajectory:{traj}" in "".join(run.stdout.split())
