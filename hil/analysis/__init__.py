"""What a run means: telemetry table, instability monitor, metrics and verdict, ideal baseline,
figures and console tables."""
