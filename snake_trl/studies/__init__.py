"""What the runs show: scores over perturbed starts, run records, statistics and claims, the
frontiers, the matched-speed comparison, plots and the report. Imports every other layer."""
