"""Batched experiment runners composed from problems and algorithms (no files, no plots)."""

from jiwoa.experiments.study import Arm, Cell, run_arm, run_cell, run_group, run_study
from jiwoa.experiments.sweeps import sweep_param, sweep_params

__all__ = ["Arm", "Cell", "run_arm", "run_cell", "run_group", "run_study", "sweep_param",
           "sweep_params"]
