"""Tools: tables and text of a comparison, figures, provenance of every result."""
