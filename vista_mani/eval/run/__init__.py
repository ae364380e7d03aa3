"""The evaluation runner: config, worker pool, episode loop, episode records and one scorer per task."""
