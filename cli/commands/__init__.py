"""One module per command; :data:`cli.app.COMMANDS` imports a module only when its command runs."""
