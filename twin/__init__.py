"""forceu-twin: twin package."""
