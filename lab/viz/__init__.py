"""Pictures: rerun recordings and matplotlib summary panels."""
