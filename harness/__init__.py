"""evade.harness."""
