"""CLI and orchestration: wires renderer, denoisers, metrics and reports together."""
