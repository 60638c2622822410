"""One APIRouter per resource; :func:`u6d_bench.leaderboard.web.app.create_app` includes them."""
