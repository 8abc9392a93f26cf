"""Name the markers found in the first (neutral) frame of every view of a take.

:func:`label_markers` ``(detections, cameras, layout) -> Labels``.  Method:

1. **Multi-view candidates** (:mod:`.views`).  Every detection pair of every two views is triangulated
   and kept when it reprojects within ``EPIPOLAR_TOL_PX`` in both (the epipolar constraint); it is
   extended by every other view with a detection at its projection.
2. **Register the layout** (:mod:`.register`).  The layout's neutral template (canonical head frame)
   starts facing the front camera at the candidates' depth; a rigid pose is fitted to the 2D detections
   of all views (one-to-one assignment per view, shrinking gate, several starts); then an affine fit
   (the speaker's proportions) and a smooth non-rigid correction on the 3D candidates.
3. **Names per view** (:mod:`.naming`).  One-to-one (Hungarian) assignment of markers to candidates,
   triangulated candidates preferred; each marker's position is projected into each view where it
   faces the camera and a Hungarian assignment per view picks its detection within a gate; two
   detections too close to tell apart are not named in that view.  The named detections are
   triangulated again (:func:`pipelines.geometry.triangulation.triangulate`, outlier views dropped).
4. **Confidence** in [0, 1] per marker: the two-sided assignment margin (how much worse the next blob
   fits this marker, and the next marker fits this blob) times the residual to the fitted layout
   (relative to how well the layout fits this speaker's face there) times the reprojection error;
   one view only halves it.  Below ``FLAG_CONFIDENCE`` the marker is flagged with the reason, below
   ``REJECT_CONFIDENCE`` it is also left NaN; a marker not found is NaN and flagged.  Nothing is
   silently assumed.
5. **Pass 2** (:mod:`.template`, run by the build once every unit is labelled): the same frame named
   again from the speaker's measured neutral template (:func:`speaker_template` of
   :mod:`.speaker_face`, ~0.1 mm instead of the layout's few mm; two names on one disc never both
   kept), posed on the pass-1 labels; :func:`relabel_markers`.  A name pass 1 doubted in
   most units (:func:`name_doubt_share`) is carried by the template too, so pass 2 flags it "confirm"
   even when it agrees.
"""

from pipelines.labeling.naming import FLAG_CONFIDENCE, REJECT_CONFIDENCE, Labels, label_markers
from pipelines.labeling.register import HEAD_FACING_FRONT
from pipelines.labeling.speaker_face import name_doubt_share, speaker_template
from pipelines.labeling.template import SpeakerTemplate, relabel_markers
from pipelines.labeling.views import triangulate_rays

__all__ = ["FLAG_CONFIDENCE", "HEAD_FACING_FRONT", "REJECT_CONFIDENCE", "Labels", "label_markers",
           "SpeakerTemplate", "name_doubt_share", "relabel_markers", "speaker_template", "triangulate_rays"]
