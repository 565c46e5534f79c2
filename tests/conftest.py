import os

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")

import gymnasium as gym  # noqa: E402
import pytest  # noqa: E402

import advdrive  # noqa: E402


@pytest.fixture
def make_env():
    """gym.make with the project's id; closes what it made."""
    made = []

    def _make(**kwargs):
        env = gym.make(advdrive.ENV_ID, **kwargs)
        made.append(env)
        return env

    yield _make
    for env in made:
        env.close()
