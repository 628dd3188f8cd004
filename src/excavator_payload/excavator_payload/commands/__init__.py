"""The offline verbs of `excavator-payload`; each module registers itself with the CLI."""
