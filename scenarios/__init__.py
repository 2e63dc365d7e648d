"""forceu-twin: scenarios package."""
