"""Fixtures for the planner tests: a real chat server on 127.0.0.1, a fake API key, scenes.

Reusable elsewhere: a test under ``tests/planner/`` gets ``chat_server`` as a fixture;
any other test can ``from chat_server import ChatServer`` once this folder is on its path.
"""

from __future__ import annotations

import numpy as np
import pytest
from chat_server import ChatServer

from mpcbuilder.driving.scene import Observation
from planner.client import ChatClient

#: A fake key: the tests look for it where it must not be.
FAKE_KEY = "sk-test-DO-NOT-LEAK-4f9c2e1b"
KEY_ENV = "MPCBUILDER_TEST_API_KEY"
IMAGE_SHAPE = (48, 160, 3)


@pytest.fixture
def chat_server():
    """A running :class:`chat_server.ChatServer`, stopped after the test."""
    with ChatServer() as server:
        yield server


@pytest.fixture
def api_key(monkeypatch):
    """Puts :data:`FAKE_KEY` in the environment variable :data:`KEY_ENV`."""
    monkeypatch.setenv(KEY_ENV, FAKE_KEY)
    return FAKE_KEY


@pytest.fixture
def make_client(chat_server, api_key):
    """``make_client(**overrides)``: a ChatClient on the test server with small timings;
    each is closed after the test (before the server stops)."""
    clients: list[ChatClient] = []

    def make(**overrides) -> ChatClient:
        options = dict(
            api_key_env=KEY_ENV,
            timeout_s=2.0,
            deadline_s=2.0,
            max_retries=3,
            backoff_s=0.02,
            backoff_max_s=0.1,
            trust_env=False,  # stay on 127.0.0.1 whatever proxy the environment names
        )
        options.update(overrides)
        clients.append(ChatClient(chat_server.base_url, "test-model", **options))
        return clients[-1]

    yield make
    for client in clients:
        client.close()


def scene(t: float = 0.0, *, image: bool = True, seed: int = 0) -> Observation:
    """Three lanes, the ego in the middle one at 25 m/s, four vehicles around it."""
    rng = np.random.default_rng(seed)
    vehicles = np.array(
        [
            [30.0 + t, 4.0, 22.0, 0.0],  # leader, own lane
            [12.0, 0.0, 27.0, 0.0],  # left lane, ahead
            [-8.0, 0.0, 26.0, 0.0],  # left lane, behind
            [40.0, 8.0, 24.0, 0.0],  # right lane, ahead
        ]
    )
    img = rng.integers(0, 256, IMAGE_SHAPE, dtype=np.uint8) if image else None
    return Observation(t, [0.0, 4.0, 0.0, 25.0], vehicles, [0.0, 4.0, 8.0], 4.0, img)


@pytest.fixture
def observation():
    """The :func:`scene` factory."""
    return scene
