"""The timeline: play/pause, frame stepping, and a strip per marker.

The strips are one image of K rows (markers) by F columns (frames), coloured by
:meth:`workbench.session.UnitSession.strip_codes`: low confidence orange, NaN (not seen) dark red,
edited blue, fine pale green.  Click a cell to go to that frame and select that marker; drag (or
Shift+click) to select a frame range for the range actions (fill gap, not visible, swap, re-track
up to).  Playing advances at the capture's frame rate with a QTimer; the video views read decoded
frames from :class:`workbench.session.FrameSource`, which decodes ahead.
"""

from __future__ import annotations

import numpy as np
from PySide6.QtCore import QRectF, QSize, Qt, QTimer, Signal
from PySide6.QtGui import QColor, QImage, QPainter, QPen, QPixmap
from PySide6.QtWidgets import QHBoxLayout, QLabel, QSlider, QToolButton, QVBoxLayout, QWidget

from workbench.session.unit import STRIP_EDITED, STRIP_LOW, STRIP_NAN, STRIP_OK

#: RGBA of each strip code.
STRIP_COLOURS = {
    STRIP_OK: (200, 230, 200, 255),
    STRIP_LOW: (255, 165, 0, 255),
    STRIP_NAN: (150, 20, 20, 255),
    STRIP_EDITED: (40, 120, 255, 255),
}
ROW_PX = 3
LABEL_PX = 0


class MarkerStrips(QWidget):
    """K x F coloured cells with the current-frame cursor, the selected marker and frame range."""

    cell_clicked = Signal(int, int, bool)  # frame, marker, shift held
    range_dragged = Signal(int, int)

    def __init__(self, parent=None):
        super().__init__(parent)
        self._image: QImage | None = None
        self._scaled: QPixmap | None = None  # the strips scaled to the widget, made once per change
        self._rgba: np.ndarray | None = None
        self.frames, self.markers = 0, 0
        self.frame, self.marker = 0, -1
        self.range: tuple[int, int] | None = None
        self._drag_from: int | None = None
        self.names: tuple[str, ...] = ()
        self.setMouseTracking(True)
        self.setMinimumHeight(60)

    def sizeHint(self) -> QSize:
        return QSize(600, max(60, self.markers * ROW_PX))

    def set_codes(self, codes: np.ndarray, names: tuple[str, ...]) -> None:
        """``codes (F, K)`` uint8 strip codes."""
        self.frames, self.markers = codes.shape
        self.names = names
        lut = np.zeros((256, 4), np.uint8)
        for code, rgba in STRIP_COLOURS.items():
            lut[code] = rgba
        self._rgba = np.ascontiguousarray(lut[codes.T])  # (K, F, 4)
        self._image = QImage(self._rgba.data, self.frames, self.markers, self.frames * 4,
                             QImage.Format.Format_RGBA8888)
        self._scaled = None
        self.updateGeometry()
        self.update()

    def code_colour(self, frame: int, marker: int) -> tuple[int, int, int, int]:
        return tuple(int(v) for v in self._rgba[marker, frame])

    def _cell(self, pos) -> tuple[int, int]:
        w, h = max(self.width(), 1), max(self.height(), 1)
        f = int(np.clip(pos.x() / w * self.frames, 0, max(self.frames - 1, 0)))
        k = int(np.clip(pos.y() / h * self.markers, 0, max(self.markers - 1, 0)))
        return f, k

    def mousePressEvent(self, event) -> None:
        if not self.frames:
            return
        f, k = self._cell(event.position())
        self._drag_from = f
        self.cell_clicked.emit(f, k, bool(event.modifiers() & Qt.KeyboardModifier.ShiftModifier))

    def mouseMoveEvent(self, event) -> None:
        if self.frames and self.markers:
            f, k = self._cell(event.position())
            self.setToolTip(f"{self.names[k] if k < len(self.names) else k}, frame {f}")
            if self._drag_from is not None and f != self._drag_from:
                self.range_dragged.emit(self._drag_from, f)

    def mouseReleaseEvent(self, event) -> None:
        self._drag_from = None

    def paintEvent(self, event) -> None:
        p = QPainter(self)
        p.fillRect(self.rect(), QColor(40, 40, 40))
        if self._image is None or not self.frames:
            return
        w, h = self.width(), self.height()
        if self._scaled is None or self._scaled.size() != self.size():
            self._scaled = QPixmap.fromImage(self._image.scaled(w, h))
        p.drawPixmap(0, 0, self._scaled)
        fw, kh = w / self.frames, h / self.markers
        if self.range is not None:
            a, b = sorted(self.range)
            p.fillRect(QRectF(a * fw, 0, (b - a + 1) * fw, h), QColor(255, 255, 255, 60))
        if 0 <= self.marker < self.markers:
            p.fillRect(QRectF(0, self.marker * kh, w, kh), QColor(255, 255, 255, 110))
        p.setPen(QPen(QColor(255, 255, 0), 1.5))
        x = (self.frame + 0.5) * fw
        p.drawLine(int(x), 0, int(x), h)


class Timeline(QWidget):
    """Transport controls, the frame slider and the marker strips.

    Signals: ``frame_changed(frame)``, ``marker_selected(marker)``, ``range_changed(first, last)``.
    """

    frame_changed = Signal(int)
    marker_selected = Signal(int)
    range_changed = Signal(int, int)

    def __init__(self, parent=None):
        super().__init__(parent)
        self.fps = 25.0
        self.frames = 0
        self.loop = True
        self._timer = QTimer(self)
        self._timer.setTimerType(Qt.TimerType.PreciseTimer)
        self._timer.timeout.connect(self._tick)
        self.play_button = QToolButton(text="Play")
        self.play_button.setToolTip("Play / pause (Space)")
        self.play_button.clicked.connect(self.toggle_play)
        self.back_button = QToolButton(text="<")
        self.back_button.setToolTip("Previous frame (Left)")
        self.back_button.clicked.connect(lambda: self.step(-1))
        self.next_button = QToolButton(text=">")
        self.next_button.setToolTip("Next frame (Right)")
        self.next_button.clicked.connect(lambda: self.step(1))
        self.slider = QSlider(Qt.Orientation.Horizontal)
        self.slider.valueChanged.connect(self._slider_moved)
        self.label = QLabel("frame -")
        self.label.setMinimumWidth(170)
        self.strips = MarkerStrips()
        self.strips.cell_clicked.connect(self._cell_clicked)
        self.strips.range_dragged.connect(self.set_range)
        top = QHBoxLayout()
        for w in (self.back_button, self.play_button, self.next_button):
            top.addWidget(w)
        top.addWidget(self.slider, 1)
        top.addWidget(self.label)
        legend = QLabel("strips: <span style='color:#ffa500'>&#9632;</span> low confidence  "
                        "<span style='color:#961414'>&#9632;</span> not seen (NaN)  "
                        "<span style='color:#2878ff'>&#9632;</span> edited")
        layout = QVBoxLayout(self)
        layout.setContentsMargins(0, 0, 0, 0)
        layout.addLayout(top)
        layout.addWidget(self.strips, 1)
        layout.addWidget(legend)

    # -- state ------------------------------------------------------------------------------------
    @property
    def frame(self) -> int:
        return self.slider.value()

    @property
    def playing(self) -> bool:
        return self._timer.isActive()

    @property
    def range(self) -> tuple[int, int] | None:
        return None if self.strips.range is None else tuple(sorted(self.strips.range))

    def set_take(self, frames: int, fps: float) -> None:
        self.pause()
        self.frames, self.fps = int(frames), float(fps)
        self.slider.blockSignals(True)
        self.slider.setRange(0, max(self.frames - 1, 0))
        self.slider.setValue(0)
        self.slider.blockSignals(False)
        self.strips.range = None
        self.strips.frame = 0
        self._update_label()

    def set_codes(self, codes: np.ndarray, names: tuple[str, ...]) -> None:
        self.strips.set_codes(codes, names)

    def set_frame(self, frame: int) -> None:
        frame = int(np.clip(frame, 0, max(self.frames - 1, 0)))
        if frame != self.slider.value():
            self.slider.setValue(frame)  # emits frame_changed through _slider_moved

    def set_marker(self, marker: int) -> None:
        self.strips.marker = marker
        self.strips.update()
        self._update_label()

    def set_range(self, first: int, last: int) -> None:
        self.strips.range = (int(first), int(last))
        self.strips.update()
        self._update_label()
        self.range_changed.emit(*sorted((int(first), int(last))))

    def clear_range(self) -> None:
        self.strips.range = None
        self.strips.update()
        self._update_label()

    # -- transport --------------------------------------------------------------------------------
    def step(self, delta: int) -> None:
        self.set_frame(self.frame + delta)

    def toggle_play(self) -> None:
        self.pause() if self.playing else self.play()

    def play(self) -> None:
        if self.frames > 1:
            if self.frame >= self.frames - 1:
                self.set_frame(0)
            self._timer.start(max(int(round(1000.0 / self.fps)), 1))
            self.play_button.setText("Pause")

    def pause(self) -> None:
        self._timer.stop()
        self.play_button.setText("Play")

    def _tick(self) -> None:
        if self.frame >= self.frames - 1:
            if self.loop:
                self.set_frame(0)
            else:
                self.pause()
            return
        self.step(1)

    def _slider_moved(self, value: int) -> None:
        self.strips.frame = value
        self.strips.update()
        self._update_label()
        self.frame_changed.emit(value)

    def _cell_clicked(self, frame: int, marker: int, shift: bool) -> None:
        if shift:
            self.set_range(self.frame, frame)
        else:
            self.clear_range()
        self.set_frame(frame)
        self.marker_selected.emit(marker)

    def _update_label(self) -> None:
        text = f"frame {self.frame} / {max(self.frames - 1, 0)}  ({self.frame / self.fps:.2f} s)"
        if self.range is not None:
            text += f"  range {self.range[0]}-{self.range[1]}"
        self.label.setText(text)
