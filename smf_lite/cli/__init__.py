"""The command line's commands, one module each (``python -m smf_lite <command>``)."""
