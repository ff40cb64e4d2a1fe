"""Lean spinning of the bench nodes' per-step subscriptions (see hot_loop.HotLoop)."""
from .hot_loop import HotLoop

__all__ = ["HotLoop"]
