"""pytest setup for tests/hil: registers the `hil` marker (needs a vcan bus, maybe a qemu guest)."""

import pytest


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line(
        "markers",
        "hil: needs a real vcan bus (boots the run-on-vcan guest if the host has none); "
        "slow, deselect with -m 'not hil'",
    )
