"""dhkit.viz"""
