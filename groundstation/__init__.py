"""evade.groundstation."""
