"""The leaderboard app factory, kept at its old import path for the CLI, tests and
``uvicorn u6d_bench.leaderboard.app:app_from_env --factory``; it lives in
:mod:`u6d_bench.leaderboard.web.app` (routes in :mod:`u6d_bench.leaderboard.web.routes`)."""

from u6d_bench.leaderboard.web.app import app_from_env, create_app

__all__ = ["app_from_env", "create_app"]
