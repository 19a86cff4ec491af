"""faceskin.edit."""
