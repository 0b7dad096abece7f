"""Reports: a comparison's summary tables, words and figures, written from a runner's
results (the pair's and a team's)."""
