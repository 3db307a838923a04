"""dhkit.reports"""
