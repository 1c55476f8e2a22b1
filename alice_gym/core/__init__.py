"""The pure core: demonstrations, sub-goals, metrics, the analytic solver and recipes.

Plain numpy (with shapely for geometry and matplotlib for figures): nothing here
imports a simulator, Gymnasium or torch.  Every layer above builds on it.
"""
