"""macn_sweep: training grids (worlds x learners x seeds) run as trials, locally or on Ray."""
