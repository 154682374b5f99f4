"""One module per CLI command (see ropemocap_addon.core.cli.COMMANDS)."""
