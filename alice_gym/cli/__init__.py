"""Every command of ``alice-gym``: the top layer, imported by nothing inside the package."""

from __future__ import annotations

from alice_gym.cli.app import main

__all__ = ["main"]
