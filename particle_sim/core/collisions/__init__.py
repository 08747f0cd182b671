"""Flight between kicks: straight lines, and the collisions and walls the scene names, found event by event.

``Flight`` picks an engine: ``fast``, event-driven, finding partners either in the 27 cells of a grid around
each particle (``fast.py``) or in neighbour lists of bounding spheres (``lists.py``); ``reference``, all pairs
at every event, the oracle; ``discrete``, fixed steps, the naive baseline. ``contact`` holds the times of
impact and the responses they share; ``cells`` the cell grid and the neighbour search.
"""
from .flight import Flight

__all__ = ['Flight']
