"""The dhkit command line (installed as ``dhkit_cli``): parses options, calls dhkit, prints with rich."""
