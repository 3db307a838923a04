"""dhkit.net"""
