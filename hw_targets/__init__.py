"""Hardware targets that receive NIR graphs only (never torch objects)."""
