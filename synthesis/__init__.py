"""Synthesis and preview: timing adapters, frame selection, coarticulation, face deformation,
rendering.  Reads a database; no Qt."""
