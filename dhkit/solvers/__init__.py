"""dhkit.solvers"""
