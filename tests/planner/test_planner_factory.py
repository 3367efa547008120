import doctest
import importlib

import pytest

from mpcbuilder.driving.commands import PID_COMMANDS
from planner import __all__ as public
from planner.asynchronous import AsyncPlanner
from planner.base import Planner
from planner.factory import make_planner, planner_kinds, register_planner
from planner.lvlm import LVLMPlanner
from planner.recording import RecordingClient


def test_openai_kind(tmp_path):
    planner = make_planner(
        "openai",
        base_url="http://127.0.0.1:9/v1",
        model="m",
        api_key_env="MPCBUILDER_UNSET_KEY",
        commands=PID_COMMANDS,
        safety=False,
        vision=False,
        deadline_s=5.0,
    )
    assert isinstance(planner, LVLMPlanner) and isinstance(planner, Planner)
    assert planner.commands == PID_COMMANDS and not planner.prompt.safety
    assert planner.backend.url == "http://127.0.0.1:9/v1/chat/completions"
    assert planner.deadline_s == 5.0
    recorded = make_planner(
        "openai", record=tmp_path / "r.jsonl", api_key_env="MPCBUILDER_UNSET_KEY"
    )
    assert isinstance(recorded.backend, RecordingClient)
    assert recorded.backend.params["model"] == "gpt-4o"
    wrapped = make_planner("openai", asynchronous=True, api_key_env="MPCBUILDER_UNSET_KEY")
    assert isinstance(wrapped, AsyncPlanner)
    wrapped.close()


def test_unknown_and_registered_kinds():
    with pytest.raises(ValueError, match="known: \\['local', 'offline', 'openai', 'replay'"):
        make_planner("gpt-5-turbo")
    with pytest.raises(ValueError, match="already registered"):
        register_planner("openai", lambda **kw: None)
    with pytest.raises(FileNotFoundError):
        make_planner("replay", recording="/nonexistent/recording.jsonl")
    assert {"offline", "openai", "replay"} <= set(planner_kinds())


def test_public_surface():
    import planner

    for name in public:
        assert hasattr(planner, name), name


@pytest.mark.parametrize(
    "module",
    [
        "accounting",
        "asynchronous",
        "client",
        "factory",
        "lvlm",
        "parse",
        "png",
        "prompt",
        "recording",
    ],
)
def test_doctests(module):
    result = doctest.testmod(importlib.import_module(f"planner.{module}"))
    assert result.failed == 0
