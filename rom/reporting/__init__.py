"""Reports at the edge: plain-text tables and the self-contained HTML report."""
