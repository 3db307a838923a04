"""dhkit.devices"""
