"""Flight between kicks: straight lines, and the collisions and walls the scene names, found event by event.

``Flight`` picks an engine: ``fast``, event-driven, finding partners either in the 27 cells of a grid
around each particle (``fast_cells.py``) or in neighbour lists of bounding spheres, fixed or swept by each
particle's flight (``fast_lists.py``), behind one small interface (``flight.Neighbours``); ``reference``, all
pairs at every event, the oracle; ``discrete``, fixed steps, the naive baseline. ``contact`` holds the times of
impact, the responses and the event kinds they share; ``cells`` the cell grid, its buckets and the neighbour
search; ``calendar`` the event queue; ``buffers`` the plans' arrays, kept from one plan to the next.
"""
from .flight import Flight

__all__ = ['Flight']
