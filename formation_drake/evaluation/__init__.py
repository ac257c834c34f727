"""What a run measured: metrics, safety margins and the verdict (pure numpy)."""
