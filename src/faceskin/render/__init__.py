"""faceskin.render."""
