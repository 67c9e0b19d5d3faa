"""The preflight: one real decision before any trial turns a dead, wrong or non-LLM endpoint into one clear
EndpointError, and the openai-compatible backend negotiates the structured-output mode the server takes."""

from __future__ import annotations

import json

import pytest

from llm_server import FaultPlan, LoopbackLLMServer, NonLLMServer, closed_port_url, wire_format
from llmforage.decisions.synthetic import synthetic_batch
from llmforage.llm import BackendConfigError, EndpointError
from llmforage.llm.base import Backend
from llmforage.llm.openai_chat import RESPONSE_FORMATS, WIRE_FORMATS, OpenAICompatibleBackend
from llmforage.llm.openai_responses import OpenAIResponsesBackend
from llmforage.llm.preflight import PREFLIGHT_ROBOT, check_base_url
from llmforage.policies.llm import LLMPolicy


@pytest.mark.parametrize(
    ("url", "why"),
    [
        ("not a url", "not an http:// or https:// URL"),
        ("ftp://example.org/v1", "not an http:// or https:// URL"),
        ("127.0.0.1:8000/v1", "not an http:// or https:// URL"),
        ("http:///v1", "not an http:// or https:// URL"),
        ("http://256.256.256.256/v1", "'256.256.256.256' is not a valid IP address or host name"),
        ("http://1.2.3/v1", "'1.2.3' is not a valid IP address"),
        ("http://bad_host!/v1", "is not a valid IP address or host name"),
        ("http://127.0.0.1:99999/v1", "ports are 1 to 65535"),
        ("http://127.0.0.1:0/v1", "port 0"),
    ],
)
def test_a_base_url_that_is_no_url_is_refused_when_the_backend_is_built(url, why):
    with pytest.raises(BackendConfigError, match="base_url") as refused:
        OpenAICompatibleBackend("m", base_url=url)
    assert why in str(refused.value) and repr(url) in str(refused.value)
    with pytest.raises(BackendConfigError, match="base_url"):
        OpenAIResponsesBackend(base_url=url, api_key="k")


@pytest.mark.parametrize(
    "url",
    ["http://127.0.0.1:8000/v1", "https://api.openai.com/v1", "http://[::1]:8080/v1", "http://llm.lan./v1"],
)
def test_real_base_urls_pass(url):
    assert check_base_url(url) == url


def test_a_closed_port_fails_the_preflight_at_once():
    backend = OpenAICompatibleBackend("m", base_url=closed_port_url())
    with pytest.raises(EndpointError, match=r"cannot connect to http://127\.0\.0\.1:") as failed:
        backend.preflight(30.0)
    assert "is the server running" in str(failed.value)


@pytest.mark.parametrize(("kind", "why"), [("404", "HTTP 404"), ("html", "not an OpenAI-compatible API")])
@pytest.mark.parametrize("backend_class", [OpenAICompatibleBackend, OpenAIResponsesBackend])
def test_a_server_that_is_no_llm_fails_the_preflight(kind, why, backend_class):
    with NonLLMServer(kind) as server:
        if backend_class is OpenAICompatibleBackend:
            backend = backend_class("m", base_url=server.base_url)
        else:
            backend = backend_class(base_url=server.base_url, api_key="k")
        with pytest.raises(EndpointError, match=why):
            backend.preflight(30.0)
        assert server.hits == 1  # one request, no negotiation over an endpoint that is not there


def test_a_server_that_answers_too_late_fails_the_preflight(monkeypatch):
    import llmforage.llm.preflight as preflight

    monkeypatch.setattr(preflight, "PREFLIGHT_MIN_BUDGET_S", 0.3)
    with LoopbackLLMServer(FaultPlan(default="slow"), slow_seconds=5.0) as server:
        backend = OpenAICompatibleBackend("m", base_url=server.base_url)
        with pytest.raises(EndpointError, match=r"sent no answer within 0\.3 s"):
            backend.preflight(0.3)


@pytest.mark.parametrize(
    ("refused", "requested", "negotiated"),
    [
        ({}, "auto", "json_schema"),
        ({"json_schema": 500}, "auto", "json_object+schema"),  # llama.cpp's server
        ({"json_schema": 400, "json_object+schema": 400}, "auto", "json_object"),
        ({"json_schema": 422, "json_object+schema": 400, "json_object": 400}, "auto", "text"),
        ({"json_object+schema": 400}, "json_object", "json_object"),
        ({}, "text", "text"),
    ],
)
def test_the_openai_compatible_backend_negotiates_the_format_the_server_takes(refused, requested, negotiated):
    with LoopbackLLMServer(refuse_formats=refused) as server:
        backend = OpenAICompatibleBackend("m", base_url=server.base_url, response_format=requested)
        report = backend.preflight(10.0)
        with LLMPolicy(backend, timeout=10.0) as policy:
            policy.decide(synthetic_batch([{"robot": 2}]))
            assert policy.metrics()["response_format"] == negotiated
        tried = [wire_format(r["body"]) for r in server.requests]
    candidates = RESPONSE_FORMATS[requested]
    assert report["response_format"] == backend.response_format == negotiated
    assert list(report["refused_formats"]) == list(candidates[: candidates.index(negotiated)])
    assert report["answer_valid"] and report["checked"]
    # the server saw only the accepted format's preflight question (refused ones are answered before
    # admission) and then the run's questions in the same format
    assert tried == [negotiated, negotiated]
    assert json.loads(server.requests[0]["body"]["messages"][1]["content"])["robot_id"] == PREFLIGHT_ROBOT
    assert backend.describe()["response_format"] == negotiated  # what the answer cache's key holds


def test_every_format_refused_is_one_error_naming_each():
    with LoopbackLLMServer(refuse_formats={mode: 500 for mode in WIRE_FORMATS}) as server:
        backend = OpenAICompatibleBackend("m", base_url=server.base_url)
        with pytest.raises(EndpointError, match="refused every structured-output mode") as failed:
            backend.preflight(10.0)
    for mode in WIRE_FORMATS:
        assert f"{mode}: HTTP 500" in str(failed.value)


def test_the_json_object_with_schema_wire_format():
    with LoopbackLLMServer() as server:
        backend = OpenAICompatibleBackend("m", base_url=server.base_url, response_format="json_object+schema")
        with LLMPolicy(backend, timeout=10.0) as policy:
            policy.decide(synthetic_batch([{}]))
    (sent,) = server.requests
    response_format = sent["body"]["response_format"]
    assert response_format["type"] == "json_object"
    assert response_format["schema"]["properties"]["action"]["enum"][0] == "USE_SITE_FIDELITY"


def test_an_unknown_format_is_a_config_error():
    with pytest.raises(BackendConfigError, match=r"response_format = 'yaml'; allowed: auto, json_schema"):
        OpenAICompatibleBackend("m", response_format="yaml")


def test_the_responses_backend_preflight_reports_its_format():
    with LoopbackLLMServer() as server:
        report = OpenAIResponsesBackend(base_url=server.base_url, api_key="k").preflight(10.0)
    assert report["response_format"] == "json_schema" and report["answer_valid"]
    assert server.requests[0]["path"] == "/v1/responses"


def test_an_in_process_backend_has_nothing_to_check():
    assert Backend().preflight(1.0)["checked"] is False


def test_a_sweep_negotiates_once_and_every_task_uses_that_format(tmp_path):
    from llm_server import LLM_EXPERIMENT
    from llmforage.config.experiment import parse_experiment
    from llmforage.experiments.executors import make_executor
    from llmforage.experiments.store import ResultsStore
    from llmforage.experiments.sweep import run_sweep

    with LoopbackLLMServer(refuse_formats={"json_schema": 500}) as server:
        text = LLM_EXPERIMENT.format(url=server.base_url).replace("trials = 1", "trials = 2\nbatch = 1")
        loaded = parse_experiment(text, "exp.toml", str(tmp_path))
        summary = run_sweep(loaded, tmp_path / "s.sqlite", make_executor("inline"))
        formats = [wire_format(r["body"]) for r in server.requests]
    assert summary.preflight["LLM"]["response_format"] == "json_object+schema"
    assert summary.trials_failed == 0 and formats and set(formats) == {"json_object+schema"}
    # one preflight question for the sweep, not one per task (robot tb0_10000 asks it)
    asked = [json.loads(r["body"]["messages"][1]["content"])["robot_id"] for r in server.requests]
    assert asked.count(PREFLIGHT_ROBOT) == 1
    with ResultsStore.open_existing(tmp_path / "s.sqlite") as store:
        metrics = store.llm_metrics()
    assert len(metrics) == 2 and {m["metrics"]["response_format"] for m in metrics} == {"json_object+schema"}
