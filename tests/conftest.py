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


def pytest_collection_modifyitems(items):
    """Tests that share a module-scoped fixture (a trained run, a finished sweep) go to one xdist worker under
    ``--dist loadgroup`` (make test), so the fixture is built once per suite, not once per worker."""
    for item in items:
        defs = item._fixtureinfo.name2fixturedefs.values()
        if any(chain[-1].scope == "module" for chain in defs):
            item.add_marker(pytest.mark.xdist_group(item.module.__name__))
