"""Flight between kicks: straight lines, and the collisions and walls the scene names, found event by event.

``Flight`` picks an engine (``fast``: event-driven over a cell grid; ``reference``: all pairs, the oracle;
``discrete``: fixed steps, the naive baseline); ``contact`` holds the times of impact and the responses they
share; ``cells`` the cell grid and the neighbour search.
"""
from .flight import Flight

__all__ = ['Flight']
