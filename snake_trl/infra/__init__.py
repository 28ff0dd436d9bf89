"""Run infrastructure without torch: atomic writes and journals, the run lock, run directories
and the sweep runner. Imports nothing else of the package."""
