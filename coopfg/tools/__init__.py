"""Tools: figures and the provenance of every result (what made it), below the runners
that write them."""
