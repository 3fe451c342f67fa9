"""One small module per Meta-World task: bounds, collision plan, reset placement, object readout, reward."""
