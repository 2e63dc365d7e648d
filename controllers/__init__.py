"""forceu-twin: controllers package."""
