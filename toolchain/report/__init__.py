"""The energy/latency comparison report: collect run outputs, build tables, plots and answers."""
