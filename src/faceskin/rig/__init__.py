"""faceskin.rig."""
