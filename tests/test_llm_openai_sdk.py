"""The OpenAI backends against the openai SDK's own types, not only against our loopback server.

The requests our backends send are validated with the SDK's request types (its TypedDicts, read strictly:
what OpenAI's API refuses -- an unknown field, a wrong type -- fails here too), and the response bodies the
Responses backend reads are documented examples parsed with the SDK's pydantic models
(``openai.types.responses.Response``).  No network: the examples are copied here, each with its source.
"""

from __future__ import annotations

import json

import httpx
import pytest
from openai.types.chat import ChatCompletion
from openai.types.responses import Response

from llm_server import LoopbackLLMServer, _chat_payload, _responses_payload, request_errors
from llmforage.decisions.synthetic import synthetic_batch
from llmforage.engine.codes import Event
from llmforage.llm.openai_chat import OpenAICompatibleBackend
from llmforage.llm.openai_responses import OpenAIResponsesBackend
from llmforage.policies.llm import LLMPolicy

ONE_OF_EACH = [
    {"robot": 0, "event": Event.POST_DEPOSIT_DECISION},
    {"robot": 1, "event": Event.CENTRAL_ZONE_ARRIVAL_DECISION, "has_site": False},
    {"robot": 2, "event": Event.SEARCH_STARVATION_DECISION, "search_elapsed": 95.0},
]

#: The example response of "Create a model response" in OpenAI's API reference
#: (https://platform.openai.com/docs/api-reference/responses/create, the "Text input" example; the same body
#: the SDK's docs link to for ``client.responses.create``).
API_REFERENCE_EXAMPLE = {
    "id": "resp_67ccd2bed1ec8190b14f964abc0542670bb6a6b452d3795b",
    "object": "response",
    "created_at": 1741476542,
    "status": "completed",
    "error": None,
    "incomplete_details": None,
    "instructions": None,
    "max_output_tokens": None,
    "model": "gpt-4.1-2025-04-14",
    "output": [
        {
            "type": "message",
            "id": "msg_67ccd2bf17f0819081ff3bb2cf6508e60bb6a6b452d3795b",
            "status": "completed",
            "role": "assistant",
            "content": [
                {
                    "type": "output_text",
                    "text": (
                        "In a peaceful grove beneath a silver moon, a unicorn named Lumina discovered a "
                        "hidden pool that reflected the stars. As she dipped her horn into the water, the "
                        "pool began to shimmer, revealing a pathway to a magical realm of endless night "
                        "skies. Filled with wonder, Lumina whispered a wish for all who dream to find their "
                        "own hidden magic, and as she glanced back, her hoofprints sparkled like stardust."
                    ),
                    "annotations": [],
                }
            ],
        }
    ],
    "parallel_tool_calls": True,
    "previous_response_id": None,
    "reasoning": {"effort": None, "summary": None},
    "store": True,
    "temperature": 1.0,
    "text": {"format": {"type": "text"}},
    "tool_choice": "auto",
    "tools": [],
    "top_p": 1.0,
    "truncation": "disabled",
    "usage": {
        "input_tokens": 36,
        "input_tokens_details": {"cached_tokens": 0},
        "output_tokens": 87,
        "output_tokens_details": {"reasoning_tokens": 0},
        "total_tokens": 123,
    },
    "user": None,
    "metadata": {},
}

#: A body recorded from the live API by the SDK's own test suite: openai-python,
#: tests/lib/responses/test_responses.py, ``test_output_text`` ("all the snapshots in this file are
#: auto-generated from the live API").
SDK_RECORDED_EXAMPLE = {
    "id": "resp_689a0b2545288193953c892439b42e2800b2e36c65a1fd4b",
    "object": "response",
    "created_at": 1754925861,
    "status": "completed",
    "background": False,
    "error": None,
    "incomplete_details": None,
    "instructions": None,
    "max_output_tokens": None,
    "max_tool_calls": None,
    "model": "gpt-4o-mini-2024-07-18",
    "output": [
        {
            "id": "msg_689a0b2637b08193ac478e568f49e3f900b2e36c65a1fd4b",
            "type": "message",
            "status": "completed",
            "content": [
                {
                    "type": "output_text",
                    "annotations": [],
                    "logprobs": [],
                    "text": "I can't provide real-time updates, but you can easily check the current weather "
                    "in San Francisco using a weather website or app. Typically, San Francisco has cool, "
                    "foggy summers and mild winters, so it's good to be prepared for variable weather!",
                }
            ],
            "role": "assistant",
        }
    ],
    "parallel_tool_calls": True,
    "previous_response_id": None,
    "prompt_cache_key": None,
    "reasoning": {"effort": None, "summary": None},
    "safety_identifier": None,
    "service_tier": "default",
    "store": True,
    "temperature": 1.0,
    "text": {"format": {"type": "text"}, "verbosity": "medium"},
    "tool_choice": "auto",
    "tools": [],
    "top_logprobs": 0,
    "top_p": 1.0,
    "truncation": "disabled",
    "usage": {
        "input_tokens": 14,
        "input_tokens_details": {"cached_tokens": 0},
        "output_tokens": 50,
        "output_tokens_details": {"reasoning_tokens": 0},
        "total_tokens": 64,
    },
    "user": None,
    "metadata": {},
}

#: What a reasoning model (the paper's gpt-5-mini) answers: a reasoning item before the message.  Built from
#: the SDK recorded example above with one item of the SDK's ``ResponseReasoningItem`` type (id, summary,
#: type; openai/types/responses/response_reasoning_item.py) and reasoning tokens in the usage.
REASONING_EXAMPLE = {
    **SDK_RECORDED_EXAMPLE,
    "model": "gpt-5-mini-2025-08-07",
    "reasoning": {"effort": "low", "summary": None},
    "output": [
        {"id": "rs_689a0b2545288193953c892439b42e2800b2e36c65a1fd4b", "type": "reasoning", "summary": []},
        *SDK_RECORDED_EXAMPLE["output"],
    ],
    "usage": {
        "input_tokens": 414,
        "input_tokens_details": {"cached_tokens": 0},
        "output_tokens": 212,
        "output_tokens_details": {"reasoning_tokens": 192},
        "total_tokens": 626,
    },
}

EXAMPLES = {"api-reference": API_REFERENCE_EXAMPLE, "sdk-recorded": SDK_RECORDED_EXAMPLE}


def current(example: dict) -> dict:
    """``example`` as the API answers today: the installed SDK's ``InputTokensDetails`` requires
    ``cache_write_tokens``, which the API added after these examples were written (0: nothing cached)."""
    usage = example["usage"]
    details = {**usage["input_tokens_details"], "cache_write_tokens": 0}
    return {**example, "usage": {**usage, "input_tokens_details": details}}


@pytest.mark.parametrize("name", [*sorted(EXAMPLES), "reasoning"])
def test_the_documented_examples_are_what_the_sdk_reads(name):
    # the examples are faithful: the SDK's own model validates them and finds the documented text
    example = current(EXAMPLES.get(name, REASONING_EXAMPLE))
    response = Response.model_validate(example)
    assert response.output_text == example["output"][-1]["content"][0]["text"]
    assert response.usage.input_tokens == example["usage"]["input_tokens"]


@pytest.mark.parametrize("name", [*sorted(EXAMPLES), "reasoning"])
def test_the_responses_backend_reads_documented_response_bodies(name):
    # served as documented: the SDK reads a body as it comes, so an older body must be read too
    example = EXAMPLES.get(name, REASONING_EXAMPLE)
    with LoopbackLLMServer(responses_example=example) as server:
        backend = OpenAIResponsesBackend(base_url=server.base_url, api_key="test-key")
        with LLMPolicy(backend, timeout=10.0) as policy:
            policy.decide(synthetic_batch(ONE_OF_EACH))
            records = list(policy.records)
            metrics = policy.metrics()
    assert server.rejected == []
    assert [r.fallback for r in records] == [None, None, None]
    # the action is the answer the server put into the documented body (the loopback server's rule)
    assert [r.action for r in records] == ["USE_SITE_FIDELITY", "FOLLOW_PHEROMONE", "RETURN_FOR_INFO"]
    assert all(json.loads(r.raw_answer)["rationale"] == "scripted good answer" for r in records)
    # usage comes from the body's own fields
    assert metrics["tokens_in"] == 3 * example["usage"]["input_tokens"]
    assert metrics["tokens_out"] == 3 * example["usage"]["output_tokens"]


def _ask_one_of_each(backend) -> None:
    with LLMPolicy(backend, timeout=10.0) as policy:
        policy.decide(synthetic_batch(ONE_OF_EACH))
        assert policy.metrics()["fallbacks_total"] == 0


@pytest.mark.parametrize(
    "options",
    [
        {},
        {"reasoning_effort": None},
        {"structured": False},
        {"model": "gpt-4.1-mini", "max_output_tokens": 64},
    ],
    ids=["paper", "no-reasoning", "unstructured", "other-model"],
)
def test_the_responses_backend_sends_what_the_sdk_types_allow(options):
    with LoopbackLLMServer() as server:
        _ask_one_of_each(OpenAIResponsesBackend(base_url=server.base_url, api_key="test-key", **options))
    assert server.rejected == [] and len(server.requests) == 3
    for sent in server.requests:
        assert request_errors("/v1/responses", sent["body"]) == []
        assert set(sent["body"]) <= {"model", "input", "max_output_tokens", "reasoning", "text"}


@pytest.mark.parametrize("response_format", ["json_schema", "json_object", "text"])
def test_the_chat_backend_sends_what_the_sdk_types_allow(response_format):
    with LoopbackLLMServer() as server:
        backend = OpenAICompatibleBackend(
            "m", base_url=server.base_url, response_format=response_format, temperature=0.3
        )
        _ask_one_of_each(backend)
    assert server.rejected == [] and len(server.requests) == 3
    for sent in server.requests:
        assert request_errors("/v1/chat/completions", sent["body"]) == []


def test_the_loopback_answers_parse_with_the_sdk_models():
    body = {"model": "gpt-5-mini", "input": [{"role": "user", "content": "{}"}]}
    text = json.dumps({"action": "UNINFORMED_SEARCH", "rationale": ""})
    assert Response.model_validate(_responses_payload(body, text, 10, "m")).output_text == text
    chat = ChatCompletion.model_validate(_chat_payload(body, text, 10, "m"))
    assert chat.choices[0].message.content == text


GOOD = {
    "model": "gpt-5-mini",
    "input": [{"role": "system", "content": "s"}, {"role": "user", "content": "{}"}],
    "max_output_tokens": 1024,
    "reasoning": {"effort": "low"},
    "text": {"format": {"type": "json_schema", "name": "n", "schema": {"type": "object"}, "strict": True}},
}


@pytest.mark.parametrize(
    ("change", "param", "code"),
    [
        ({"temprature": 0.2}, "temprature", "unknown_parameter"),  # a misspelt field
        ({"max_output_tokens": "1024"}, "max_output_tokens", "invalid_value"),  # a wrong type
        ({"reasoning": {"effort": "extreme"}}, "reasoning.effort", "invalid_value"),
        ({"reasoning": {"effort": "low", "budget": 3}}, "reasoning.budget", "unknown_parameter"),
        ({"response_format": {"type": "json_object"}}, "response_format", "unknown_parameter"),  # chat's
    ],
)
def test_the_loopback_server_refuses_what_the_api_refuses(change, param, code):
    assert request_errors("/v1/responses", GOOD) == []
    with LoopbackLLMServer() as server:
        reply = httpx.post(f"{server.base_url}/responses", json={**GOOD, **change}, timeout=10.0)
    assert reply.status_code == 400
    error = reply.json()["error"]
    assert error["type"] == "invalid_request_error"
    assert error["param"] == param and error["code"] == code
    assert len(server.rejected) == 1 and server.requests == []


def test_a_request_the_api_refuses_is_a_transport_fallback(monkeypatch):
    # a backend that sent a field the API does not know would fall back on every decision
    from openai.resources.responses import AsyncResponses

    create = AsyncResponses.create
    monkeypatch.setattr(
        AsyncResponses, "create", lambda self, **kw: create(self, **kw, extra_body={"temprature": 0.2})
    )
    with LoopbackLLMServer() as server:
        backend = OpenAIResponsesBackend(base_url=server.base_url, api_key="test-key")
        with LLMPolicy(backend, timeout=10.0, max_failure_rate=1.0) as policy:
            policy.decide(synthetic_batch(ONE_OF_EACH[:1]))
            (record,) = policy.records
    assert record.fallback == "transport" and "HTTP 400" in record.error and "temprature" in record.error
    assert len(server.rejected) == 1
