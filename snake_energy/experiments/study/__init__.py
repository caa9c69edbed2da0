"""The paper's parameter study (Figs. 2-7): grids, a parallel runner, property checks, figures, report."""
