"""The recipes: runnable scripts in a checkout, ``snake_trl.recipes`` in a wheel, and the
subcommands of ``snake-trl`` (`snake_trl.cli`)."""
