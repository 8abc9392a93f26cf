"""The Tracks tab's review of doubtful names (a mixin of :class:`workbench.gui.tracks_tab.TracksTab`).

The labeling flags a name "confirm" when another marker's name fits it almost as well
(docs/labeling.md).  :meth:`ConfirmActions.review_name` shows the take's labeling frame (frame 0,
where the names were given) with the marker and its partner selected and both names drawn in every
view; then one key answers:

- ``A`` (:meth:`ConfirmActions.accept_name`): the names are right: an ``AcceptName`` journal record
  for the marker, and for its partner too when the partner's own "confirm" names this marker (one
  undo step: the pair is one question);
- ``W`` (:meth:`ConfirmActions.swap_names`): the two names are exchanged over the whole take
  (``SwapMarkers`` 0..last), which answers both;
- ``Shift+A`` (the window's ``accept_name_in_every_take``): ``A`` here, then the same names accepted
  in every other take that asks about them.

``A`` and ``W`` go through the one undo stack and the journal (``Shift+A``'s other takes through
their own journals); ``name_answered`` then tells the window, which drops the answered items from the
problems list and shows the next one.
"""

from __future__ import annotations

from workbench.session import AcceptName, SwapMarkers
from workbench.session.triage import confirm_partner


class ConfirmActions:
    """Mixed into TracksTab: needs ``session``, ``marker``, ``donors``, ``views``, ``timeline``,
    ``undo_stack``, ``select_marker``, ``show_frame``, ``_ready``, ``_push``, ``name_answered``, ``message``,
    ``error``."""

    #: (marker, partner) under review, or None
    confirm_pair: tuple[int, int] | None = None
    #: the names the last ``A`` accepted
    accepted_names: tuple[str, ...] = ()

    def review_name(self, marker: int, partner: int) -> None:
        """Show frame 0 with ``marker`` and ``partner`` selected and named in every view."""
        self.timeline.set_frame(0)
        self.select_marker(marker)
        if partner >= 0:
            self.select_marker(partner, ctrl=True)
        self.confirm_pair = (marker, partner) if partner >= 0 else None
        self.show_frame(0)

    def confirm_names(self) -> set[int]:
        """The markers whose names the views draw (the pair under review)."""
        return {k for k in self.confirm_pair if k >= 0} if self.confirm_pair else set()

    def _open_flags(self) -> dict[str, str]:
        """Marker name -> partner name of the take's unanswered "confirm" flags."""
        layout = self.session.capture.layout
        return {f.marker: confirm_partner(f, layout) for f in self.session.to_confirm}

    def _pair_to_answer(self) -> tuple[int, int] | None:
        """The pair the keys answer: the one under review, else the selected marker's flag."""
        if not self._ready():
            return None
        if not self.session.has_tracks:
            self.error.emit(f"unit {self.session.name} is not tracked yet: run Build > Label, track and triangulate")
            return None
        if self.confirm_pair and self.confirm_pair[0] == self.marker:
            return self.confirm_pair
        s = self.session
        partner = self._open_flags().get(s.marker_names[self.marker])
        if not partner:
            self.error.emit(f"{s.marker_names[self.marker]}'s name is not one to confirm: pick a 'confirm name' "
                            "item in the problems list (P walks them)")
            return None
        return self.marker, s.marker_index(partner)

    def accept_name(self) -> bool:
        """The names under review are right (``A``); True when journalled."""
        pair = self._pair_to_answer()
        if pair is None:
            return False
        s, (a, b) = self.session, pair
        names = s.marker_names
        open_flags = self._open_flags()
        markers = [a] + ([b] if b >= 0 and open_flags.get(names[b]) == names[a] else [])
        if len(markers) == 1:
            ok = self._push(AcceptName(marker=a))
        else:  # one question, one undo step
            self.undo_stack.beginMacro(" and ".join(f"accept name {names[k]}" for k in markers))
            ok = all(self._push(AcceptName(marker=k)) for k in markers)
            self.undo_stack.endMacro()
        if ok:
            self.accepted_names = tuple(names[k] for k in markers)
            self._answered(f"{' and '.join(names[k] for k in markers)}: name(s) accepted")
        return ok

    def swap_names(self) -> bool:
        """Exchange the two names under review over the whole take (``W``); True when journalled."""
        pair = self._pair_to_answer()
        if pair is None:
            return False
        a, b = pair
        if b < 0:
            self.error.emit("this name has no partner to swap with: Ctrl+click the other marker and press S")
            return False
        if not self._push(SwapMarkers(marker_a=a, marker_b=b, first=0, last=self.session.frames - 1)):
            return False
        names = self.session.marker_names
        self._answered(f"{names[a]} and {names[b]} swapped over the whole take")
        return True

    def _answered(self, text: str) -> None:
        self.confirm_pair = None
        self.show_frame(self.frame)
        self.message.emit(text)
        self.name_answered.emit()

    def confirm_info(self) -> str:
        """The info line while a pair is under review ("" otherwise)."""
        if not self.confirm_pair or self.confirm_pair[0] != self.marker:
            return ""
        a, b = (self.session.marker_names[k] if k >= 0 else "?" for k in self.confirm_pair)
        return (f"confirm the names: {a} and {b} (labeled on frame 0). A: the names are right; "
                f"W: swap {a} and {b} over the whole take")
