"""The command line's commands, one module each; :mod:`sb3_hybrid_ddpg.cli` parses and dispatches."""
