"""Scene readers and the registry of normalised scenes; pure modules, no web framework."""
