"""Bench tooling: CLI (run/up/topics/echo/record/play/switch/report), metrics, MCAP recording and replay, reports."""
