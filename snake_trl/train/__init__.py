"""Learning: the recipes' config, models, objectives, collection, checkpoints, run directories,
the training loop, TRPO and the evolution strategy. Imports `sim` and `infra`, never
`studies`."""
