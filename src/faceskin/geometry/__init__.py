"""faceskin.geometry."""
