"""faceskin.cli."""
