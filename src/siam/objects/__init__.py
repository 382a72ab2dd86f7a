"""Articulated objects: ten procedural categories and loaders for external URDF/MJCF files."""

from siam.objects.registry import CATEGORIES, SEEN, UNSEEN, generate

__all__ = ["CATEGORIES", "SEEN", "UNSEEN", "generate"]
