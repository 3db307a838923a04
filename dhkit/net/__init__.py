"""dhkit.net: the control server, its protocol and its clients (asyncio, newline-delimited JSON over TCP)."""
