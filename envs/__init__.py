"""Environment presets as data: each ``*.toml`` file here is a `SnakeEnv.from_preset` name."""
