"""The subcommands of ``mira-scene``, one module each (``register`` and ``run``)."""
