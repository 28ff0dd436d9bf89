"""The simulation: the body and its task, the action modes, the equation gaits, the TorchRL and
Gymnasium envs, presets, transforms and episode metrics. Imports nothing of `train` or
`studies`."""
