"""The run / demo / map / eval commands of the CLI (registered by ``narutojax.cli``)."""

from __future__ import annotations

HANDLERS: dict = {}


def register(sub, add_common) -> None:
    """Add this module's sub-commands to the CLI's sub-parser set."""
