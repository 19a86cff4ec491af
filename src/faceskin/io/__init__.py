"""faceskin.io."""
