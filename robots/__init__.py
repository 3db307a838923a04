"""The robot files that ship with dhkit (installed as the package ``dhkit.robots``)."""
