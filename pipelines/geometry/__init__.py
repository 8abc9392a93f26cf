"""3D from the calibrated views, and the head frame (docs/geometry.md).

- :mod:`.cameras`: the one camera model (projection, rays, JSON);
- :mod:`.triangulation`: markers from 2 or 3 views, outlier views dropped;
- :mod:`.facing`: marker normals from the layout's neighbours, views that see a marker edge-on left out;
- :mod:`.normalization`: head motion removed, the canonical head frame.
"""
