"""The web application's parts (the factory is ``u6d_bench.leaderboard.app.create_app``)."""
