"""The ``armctl`` command line: thin typer commands over the library."""
