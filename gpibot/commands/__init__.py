"""The command-line commands, one module per command family (`gpibot/cli.py` registers
them). Commands sit above every other package: they may import any of them, and nothing
imports a command module."""
