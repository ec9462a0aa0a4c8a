"""The servo benchmark as a library: episodes, controllers, fine stages, the loop and its
metrics. It writes nothing itself (``experiments/servo_run.py`` does)."""
