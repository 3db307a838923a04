"""dhkit.control"""
