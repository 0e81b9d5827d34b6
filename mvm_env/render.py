"""Side-view rendering of the race car for MVMRaceEnv.

    r = Renderer("rgb_array")          # or "human"
    frame = r.render(readout)          # (H, W, 3) uint8; None in "human" mode
    r.close()
    r = human_renderer()               # a window if possible, else a TextRenderer

``readout`` is a dict with t [s], x [m], v [m/s], I [A], V [V], M_brake [N*m],
E_batt_Wh [Wh], distance_goal [m] or None, time_limit [s] or None, format (str),
and optionally omega_b [rad/s] (back wheels), slip_b [-], and V_max [V] /
M_brake_max [N*m] (gauge full scale, else the constructor's values). Unknown keys
are ignored.

Circuit view: ``Renderer(..., track=mvm_env.track.builtin("silesia_ring_2025"))`` draws,
instead of the side view, a top view of the track with the car on it (and the part of the
lap driven so far), the elevation profile z(s) with the car's position, and the read-outs.
``Renderer(...)`` gives a ``SideViewRenderer`` without a track and a ``CircuitRenderer``
with one (the env passes its format's track: None on the straight formats).
The readout then also needs s_lap [m] (distance into the lap; wrapped modulo the length on a
closed track, clamped on an open one) and may give lap (1-based), laps (of the race) and
wind_head [m/s] (head wind > 0, tail wind < 0).

Frames are drawn with matplotlib's Agg canvas (the ``plot`` extra) on one reused
figure whose artists are only updated, never re-created. "human" shows the same
frames in a pygame window (the ``render`` extra) or, without pygame, in a
matplotlib GUI window. Neither matplotlib nor pygame is imported before a
Renderer is created. ``TextRenderer`` is "human" without a window (headless, or
neither GUI library installed): one read-out line per frame on stdout, rewritten in
place with a carriage return; ``human_renderer`` picks the window or the text line.
"""

from __future__ import annotations

import importlib
import math
import os
import sys
import time
import warnings

import numpy as np

RENDER_MODES = ("rgb_array", "human")
REQUIRED_KEYS = ("t", "x", "v", "I", "V", "M_brake", "E_batt_Wh")
#: required with a track (the circuit view)
REQUIRED_KEYS_TRACK = (*REQUIRED_KEYS, "s_lap")

_PLOT_HINT = "rendering needs matplotlib: pip install 'mvm-env[plot]'"
_RENDER_HINT = ("render_mode='human' needs pygame: pip install 'mvm-env[render]' "
                "(or matplotlib with a GUI backend such as TkAgg or QtAgg)")
_NO_DISPLAY = ("render_mode='human' needs a display, but none is available ({why}); "
               "use render_mode='rgb_array' to get frames as arrays "
               "(e.g. with gymnasium.wrappers.RecordVideo)")
# matplotlib GUI backends tried in order when pygame is missing (Agg-based, so the
# frame looks the same as in rgb_array mode).
_GUI_BACKENDS = ("qtagg", "gtk4agg", "gtk3agg", "tkagg", "wxagg")

# Car drawing [m], nose at u = 0 (the car's x), driving to +u. Wheelbase
# l_f + l_b = 1.7 m of the default car; the drawn wheel radius is the default R.
_R_DRAW = 0.25
_U_BACK, _U_FRONT = -2.35, -0.65
_BODY = ((-2.95, 0.30), (-2.98, 0.52), (-2.80, 0.66), (-2.30, 0.74), (-1.85, 0.80),
         (-1.55, 1.00), (-1.25, 1.08), (-0.95, 1.02), (-0.75, 0.78), (-0.35, 0.60),
         (-0.08, 0.42), (0.0, 0.30), (-0.10, 0.18), (-2.85, 0.18))
_CANOPY = ((-1.58, 0.86), (-1.50, 0.99), (-1.25, 1.05), (-0.98, 0.99), (-0.86, 0.84))
_VIEW_BEHIND = 0.375  # fraction of the track view behind the nose

_SKY, _ROAD, _GRASS = "#dcecf6", "#4a4f55", "#7fb069"
_BODY_C, _CANOPY_C, _TYRE_C = "#c8102e", "#23384d", "#1b1b1b"
_TEXT_C, _DIM_C = "#1d2630", "#66717d"
_TRAIL_C, _RULE_C = "#3a7bd5", "#e3e7eb"

# Circuit view layout (figure fractions): map, elevation profile, read-out column.
_MAP_BOX = (0.01, 0.31, 0.60, 0.565)
_PROFILE_BOX = (0.075, 0.075, 0.525, 0.175)
_CAR_PX = 14.0          # car marker length in the map [px at the 600 x 300 size]


def _display_available(environ=None, platform=None):
    """(ok, why) for opening a window: X11/Wayland on Linux and BSD; always on
    macOS and Windows; SDL_VIDEODRIVER=dummy/offscreen counts (pygame headless)."""
    environ = os.environ if environ is None else environ
    platform = sys.platform if platform is None else platform
    if platform.startswith(("win", "cygwin", "darwin")):
        return True, ""
    if environ.get("DISPLAY") or environ.get("WAYLAND_DISPLAY"):
        return True, ""
    if environ.get("SDL_VIDEODRIVER", "").lower() in ("dummy", "offscreen"):
        return True, ""
    return False, "DISPLAY and WAYLAND_DISPLAY are unset"


def _import_matplotlib():
    try:
        import matplotlib  # noqa: F401
        from matplotlib import patches
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
        from matplotlib.lines import Line2D
    except ImportError as e:
        raise ImportError(_PLOT_HINT) from e
    return Figure, FigureCanvasAgg, patches, Line2D


def _num(readout, key, default=None):
    """Readout value as float (None if absent/None) - names the key on bad types."""
    val = readout.get(key, default)
    if val is None:
        return None
    try:
        return float(val)
    except (TypeError, ValueError):
        raise ValueError(f"readout[{key!r}] = {val!r}: must be a number") from None


def _fmt(val, spec, unit=""):
    if val is None or not math.isfinite(val):
        return "n/a"
    return f"{val:{spec}}{unit}"


class Renderer:
    """Draws readouts of the car as frames; see the module docstring.

    ``Renderer(...)`` makes the scene the track asks for: a :class:`SideViewRenderer` without
    a track (the straight formats), a :class:`CircuitRenderer` with one. This class holds what
    both share: the checked options, the figure and its blitted frames, the "human" window.

    Args:
        render_mode: "rgb_array" (frames as arrays) or "human" (a window).
        width, height: frame size in pixels (default 600 x 300).
        view_width: length of track shown [m].
        V_max, M_brake_max: gauge full scales [V], [N*m] (default: the default
            car's V_batt and M_brake_max); a readout's V_max / M_brake_max wins.
        R: wheel radius [m] used to turn the wheels from x (default car's R).
        realtime: "human" only - play at this multiple of simulated time
            (frames wait for wall-clock time); None shows frames as fast as
            they come.
        track: a mvm_env.track.Track for the circuit view (top view, elevation
            profile, read-outs; the readout then needs s_lap), or None for the
            side view of a straight (view_width, R and the gauge scales are
            unused by the circuit view).
    """

    def __new__(cls, *args, **kwargs):
        if cls is Renderer:
            cls = SideViewRenderer if kwargs.get("track") is None else CircuitRenderer
        return super().__new__(cls)

    def __init__(self, render_mode="rgb_array", *, width=600, height=300, view_width=12.0,
                 V_max=None, M_brake_max=None, R=None, realtime=1.0, track=None):
        track = _check_track(track)
        if render_mode not in RENDER_MODES:
            raise ValueError(f"render_mode = {render_mode!r}: allowed are {RENDER_MODES}")
        for name, val, lo in (("width", width, 200), ("height", height, 120)):
            if isinstance(val, bool) or not isinstance(val, (int, np.integer)) or val < lo:
                raise ValueError(f"{name} = {val!r}: must be an integer >= {lo} px")
        for name, val in (("view_width", view_width), ("V_max", V_max),
                          ("M_brake_max", M_brake_max), ("R", R), ("realtime", realtime)):
            if val is not None and not (isinstance(val, (int, float)) and math.isfinite(val)
                                        and val > 0):
                raise ValueError(f"{name} = {val!r}: must be a finite number > 0")
        if V_max is None or M_brake_max is None or R is None:
            from .params import CarParams
            car = CarParams()
            V_max = car.battery.V_batt if V_max is None else V_max
            M_brake_max = car.brakes.M_brake_max if M_brake_max is None else M_brake_max
            R = car.tyre.R if R is None else R
        self.render_mode = render_mode
        self.width, self.height = int(width), int(height)
        self.view_width = float(view_width)
        self.V_max, self.M_brake_max, self.R = float(V_max), float(M_brake_max), float(R)
        self.realtime = realtime
        self.track = track
        self._closed = False
        self._window = None   # "human": ("pygame", screen) / ("mpl", (manager, image))
        self._wall_prev = None       # "human" pacing: (wall time, sim time) last shown

        Figure, FigureCanvasAgg, patches, Line2D = _import_matplotlib()
        if render_mode == "human":
            ok, why = _display_available()
            if not ok:
                raise RuntimeError(_NO_DISPLAY.format(why=why))
            self._backend = self._pick_human_backend()
        dpi = 100.0
        self._fig = fig = Figure(figsize=(self.width / dpi, self.height / dpi), dpi=dpi,
                                 facecolor="white")
        self._canvas = FigureCanvasAgg(fig)
        # Blitting: everything that changes is "animated" and drawn over a cached
        # background in this order (a full canvas.draw() costs ~2x more).
        self._dynamic = []
        self._build(fig, patches, Line2D)
        self._canvas.draw()     # static parts only: animated artists are skipped
        self._bg = self._canvas.copy_from_bbox(fig.bbox)

    # ------------------------------------------------------------------ scene
    def _build(self, fig, patches, Line2D):
        """Add the scene's artists to ``fig``; the changing ones through ``_dyn``."""
        raise NotImplementedError

    def _update(self, readout):
        """Set the changing artists from ``readout``."""
        raise NotImplementedError

    def _dyn(self, artist):
        artist.set_animated(True)
        self._dynamic.append(artist)
        return artist

    def _progress_bar(self, fig, patches):
        """The thin bar under the header: distance to the goal, else time to the limit."""
        pax = fig.add_axes((0.015, 0.895, 0.97, 0.014))
        pax.set_axis_off()
        pax.set_xlim(0, 1)
        pax.set_ylim(0, 1)
        self._prog_bg = self._dyn(pax.add_patch(patches.Rectangle((0, 0), 1, 1, color=_RULE_C,
                                                                  lw=0)))
        self._prog = self._dyn(pax.add_patch(patches.Rectangle((0, 0), 0, 1, color=_TRAIL_C,
                                                               lw=0)))

    def _set_progress(self, t, x, goal, t_lim):
        frac = x / goal if goal else (t / t_lim if t_lim else None)
        self._prog.set_visible(frac is not None)
        self._prog_bg.set_visible(frac is not None)
        if frac is not None:
            self._prog.set_width(min(max(frac, 0.0), 1.0))

    # ------------------------------------------------------------------ frames
    def _frame(self):
        self._canvas.restore_region(self._bg)
        renderer = self._canvas.get_renderer()
        for artist in self._dynamic:
            artist.draw(renderer)        # draws nothing when invisible
        buf = np.asarray(self._canvas.buffer_rgba())
        if buf.shape[:2] != (self.height, self.width):   # float rounding of figsize
            raise RuntimeError(f"canvas is {buf.shape[1]}x{buf.shape[0]} px, "
                               f"expected {self.width}x{self.height}")
        return np.array(buf[..., :3])   # copy: the buffer is reused by the next draw

    def render(self, readout):
        """Draw ``readout``; an (H, W, 3) uint8 array ("rgb_array") or None ("human")."""
        if self._closed:
            raise RuntimeError("Renderer.render() after close(); create a new Renderer")
        self._update(readout)
        if self.render_mode == "rgb_array":
            return self._frame()
        self._show(readout)
        return None

    # ------------------------------------------------------------------ human
    def _pick_human_backend(self):
        try:
            os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
            importlib.import_module("pygame")
            return "pygame"
        except ImportError:
            pass
        import matplotlib
        from matplotlib.backends import BackendFilter, backend_registry
        interactive = set(backend_registry.list_builtin(BackendFilter.INTERACTIVE))
        current = matplotlib.get_backend().lower()
        names = ((current,) if current in _GUI_BACKENDS else ()) + _GUI_BACKENDS
        for name in names:
            if name not in interactive:
                continue
            try:
                importlib.import_module(f"matplotlib.backends.backend_{name}")
                return name
            except Exception:   # noqa: BLE001, S112 - missing toolkit: try the next one
                continue
        raise ImportError(_RENDER_HINT)

    def _open_window(self):
        caption = "mvm-env"
        try:
            if self._backend == "pygame":
                import pygame
                pygame.display.init()
                screen = pygame.display.set_mode((self.width, self.height))
                pygame.display.set_caption(caption)
                self._window = ("pygame", screen)
            else:
                # A second, GUI figure shows the Agg frames as an image, so the
                # window looks like rgb_array and pyplot's global state is untouched.
                import matplotlib
                from matplotlib.figure import Figure
                mod = importlib.import_module(f"matplotlib.backends.backend_{self._backend}")
                fig = Figure(figsize=(self.width / 100, self.height / 100), dpi=100)
                ax = fig.add_axes((0, 0, 1, 1))
                ax.set_axis_off()
                image = ax.imshow(np.zeros((self.height, self.width, 3), np.uint8),
                                  interpolation="nearest")
                with matplotlib.rc_context({"toolbar": "None"}):
                    manager = mod.FigureCanvas.new_manager(fig, 1)
                manager.set_window_title(caption)
                fig.canvas.mpl_connect("close_event", self._on_mpl_close)
                manager.show()
                self._window = ("mpl", (manager, image))
        except Exception as e:
            raise RuntimeError(_NO_DISPLAY.format(why=f"{self._backend}: {e}")) from e

    def _show(self, readout):
        if self._window is None:
            self._open_window()
        kind, win = self._window
        if win is None:                     # the user closed the window: stay quiet
            return
        if kind == "pygame":
            import pygame
            for event in pygame.event.get():
                if event.type == pygame.QUIT:
                    pygame.display.quit()
                    self._window = (kind, None)
                    warnings.warn("render window closed; further frames are not shown",
                                  stacklevel=3)
                    return
            frame = self._frame()
            pygame.surfarray.blit_array(win, frame.swapaxes(0, 1))
            pygame.display.flip()
        else:
            manager, image = win
            image.set_data(self._frame())
            manager.canvas.draw()
            manager.canvas.flush_events()
        self._pace(float(readout["t"]))

    def _on_mpl_close(self, _event):
        if self._window is not None and self._window[1] is not None:
            self._window = ("mpl", None)
            warnings.warn("render window closed; further frames are not shown", stacklevel=2)

    def _pace(self, t):
        self._wall_prev = _pace(self.realtime, self._wall_prev, t)

    def close(self):
        """Close the window (if any) and release the figure; safe to call twice."""
        if self._closed:
            return
        self._closed = True
        if self._window is not None:
            kind, win = self._window
            if kind == "pygame" and win is not None:
                import pygame
                pygame.display.quit()
            elif kind == "mpl" and win is not None:
                self._window = None          # no close warning from our own destroy
                try:
                    win[0].destroy()
                except Exception:   # noqa: BLE001, S110 - already gone with its toolkit
                    pass
            self._window = None
        self._fig = self._canvas = None


class SideViewRenderer(Renderer):
    """The side view of a straight: the car with turning wheels on a road that scrolls under
    it, the finish line when near, and gauges for speed, current, energy, slip, voltage and
    brake torque. Made by ``Renderer(...)`` without a track."""

    def __init__(self, *args, **kwargs):
        self._phi_b = 0.0            # back-wheel angle integrated from omega_b [rad]
        self._t_prev = None
        super().__init__(*args, **kwargs)

    def _build(self, fig, patches, Line2D):
        W, H = self.width, self.height
        dyn = self._dyn
        s = min(W / 600.0, H / 300.0)   # font scale
        txt = {"color": _TEXT_C, "transform": fig.transFigure, "va": "center"}

        # header: format | time | distance, then a progress bar
        self._t_format = dyn(fig.text(0.015, 0.955, "", ha="left", fontsize=10 * s,
                                      fontweight="bold", **txt))
        self._t_time = dyn(fig.text(0.50, 0.955, "", ha="center", fontsize=10 * s, **txt))
        self._t_dist = dyn(fig.text(0.985, 0.955, "", ha="right", fontsize=10 * s, **txt))
        self._progress_bar(fig, patches)

        # track: world u = x_world - x, so the car stays put and the world scrolls
        ax = self._track = fig.add_axes((0.0, 0.38, 1.0, 0.48))
        ax.set_axis_off()
        u0 = -_VIEW_BEHIND * self.view_width
        ax.set_xlim(u0, u0 + self.view_width)
        ppm = W / self.view_width                       # px per m
        y_top = 0.48 * H / ppm - 0.6
        ax.set_ylim(-0.6, y_top)
        ax.add_patch(patches.Rectangle((u0, 0), self.view_width, y_top, color=_SKY, lw=0))
        ax.add_patch(patches.Rectangle((u0, -0.08), self.view_width, 0.08, color=_GRASS, lw=0))
        ax.add_patch(patches.Rectangle((u0, -0.6), self.view_width, 0.52, color=_ROAD, lw=0))
        self._u0 = u0
        # distant hills scroll at a third of the speed: a cue of depth and motion
        self._hill_u = np.linspace(u0, u0 + self.view_width, 121)
        self._hills = dyn(ax.add_patch(patches.Polygon(np.zeros((123, 2)), closed=True,
                                                       fc="#c3dbc9", ec="none", zorder=1)))
        lw = max(1.0, s)
        self._minor = dyn(ax.add_line(Line2D([], [], color="#c9ced4", lw=lw)))
        self._major = dyn(ax.add_line(Line2D([], [], color="#f4f4f4", lw=2 * lw)))
        n_lab = int(self.view_width // 10) + 2
        self._labels = [dyn(ax.text(0, -0.42, "", ha="right", va="center", color="white",
                                    fontsize=8 * s, visible=False)) for _ in range(n_lab)]
        # finish: checkered band on the road and a banner
        checker = np.indices((6, 2)).sum(0) % 2
        self._finish = dyn(ax.imshow(checker, cmap="gray", vmin=0, vmax=1,
                                     extent=(0, 0.3, -0.6, 0), interpolation="nearest",
                                     zorder=3, visible=False))
        self._finish_pole = dyn(ax.add_line(Line2D([], [], color="#222", lw=1.5 * lw,
                                                   zorder=3)))
        banner = {"boxstyle": "square,pad=0.25", "fc": "#222", "ec": "none"}
        self._finish_txt = dyn(ax.text(0, y_top - 0.25, "FINISH", ha="center", va="center",
                                       fontsize=8 * s, fontweight="bold", color="white",
                                       zorder=4, bbox=banner, visible=False))
        # car: static, but drawn each frame so that it covers the finish pole
        # when passing it; then the turning spokes
        dyn(ax.add_patch(patches.Polygon(_BODY, closed=True, fc=_BODY_C, ec="#7a0a1c",
                                         lw=lw, zorder=5)))
        dyn(ax.add_patch(patches.Polygon(_CANOPY, closed=True, fc=_CANOPY_C, ec="none",
                                         zorder=6)))
        for uc in (_U_BACK, _U_FRONT):
            dyn(ax.add_patch(patches.Circle((uc, _R_DRAW), _R_DRAW, fc=_TYRE_C, ec="none",
                                            zorder=7)))
            dyn(ax.add_patch(patches.Circle((uc, _R_DRAW), 0.72 * _R_DRAW, fc="#9aa3ad",
                                            ec="none", zorder=7)))
        self._spokes = [dyn(ax.add_line(Line2D([], [], color="#2b2f33", lw=1.6 * lw,
                                               solid_capstyle="round", zorder=8)))
                        for _ in range(2)]

        # read-outs
        big = {"transform": fig.transFigure, "va": "baseline", "color": _TEXT_C}
        self._t_speed = dyn(fig.text(0.175, 0.15, "", ha="right", fontsize=24 * s,
                                     fontweight="bold", **big))
        fig.text(0.185, 0.15, "km/h", ha="left", fontsize=10 * s, **big | {"color": _DIM_C})
        fig.text(0.015, 0.29, "speed", ha="left", fontsize=8 * s, **big | {"color": _DIM_C})
        rows = (0.27, 0.16, 0.05)
        self._vals = {}
        for (key, label), y in zip((("I", "current"), ("E", "energy"), ("slip", "slip")), rows):
            fig.text(0.29, y, label, ha="left", fontsize=8 * s, color=_DIM_C,
                     transform=fig.transFigure, va="baseline")
            self._vals[key] = dyn(fig.text(0.56, y, "", ha="right", fontsize=11 * s,
                                           fontweight="bold", **big))
        # bar gauges for V and brake
        self._gauges = {}
        gx, gw = 0.61, 0.37
        for key, label, color, y in (("V", "voltage", "#2e9c5a", 0.25),
                                     ("M", "brake", "#d1495b", 0.08)):
            fig.text(gx, y + 0.045, label, ha="left", fontsize=8 * s, color=_DIM_C,
                     transform=fig.transFigure, va="baseline")
            val = dyn(fig.text(gx + gw, y + 0.045, "", ha="right", fontsize=11 * s,
                               fontweight="bold", **big))
            gax = fig.add_axes((gx, y, gw, 0.03))
            gax.set_axis_off()
            gax.set_xlim(0, 1)
            gax.set_ylim(0, 1)
            gax.add_patch(patches.Rectangle((0, 0), 1, 1, color="#e3e7eb", lw=0))
            bar = dyn(gax.add_patch(patches.Rectangle((0, 0), 0, 1, color=color, lw=0)))
            self._gauges[key] = (val, bar)

        fig.add_artist(Line2D([0.275, 0.275], [0.03, 0.33], color="#e3e7eb", lw=lw,
                              transform=fig.transFigure))
        fig.add_artist(Line2D([0.595, 0.595], [0.03, 0.33], color="#e3e7eb", lw=lw,
                              transform=fig.transFigure))

    def _update(self, readout):
        t, x = _checked(readout)
        v, I, V = _num(readout, "v"), _num(readout, "I"), _num(readout, "V")
        M, E = _num(readout, "M_brake"), _num(readout, "E_batt_Wh")
        goal, t_lim = _goal_and_limit(readout)
        omega_b, slip_b = _num(readout, "omega_b"), _num(readout, "slip_b")
        V_max = _num(readout, "V_max") or self.V_max
        M_max = _num(readout, "M_brake_max") or self.M_brake_max

        # header
        self._t_format.set_text(str(readout.get("format") or ""))
        self._t_time.set_text(f"t  {t:.2f} s" + (f" / {t_lim:g} s" if t_lim else ""))
        self._t_dist.set_text(f"x  {x:.1f} m" + (f" / {goal:g} m" if goal else ""))
        self._set_progress(t, x, goal, t_lim)

        # world scrolls under the car
        lo, hi = x + self._u0, x + self._u0 + self.view_width
        m = np.arange(math.floor(lo), math.ceil(hi) + 1, dtype=float)
        self._minor.set_data(_segments(m - x, 0.0, -0.12))
        maj = np.arange(math.ceil(lo / 10) * 10, hi + 10, 10.0)
        self._major.set_data(_segments(maj - x, 0.0, -0.28))
        for i, lab in enumerate(self._labels):
            if i < len(maj):
                lab.set_position((maj[i] - x - 0.12, -0.42))
                lab.set_text(f"{maj[i]:.0f} m")
            lab.set_visible(i < len(maj))
        show_fin = goal is not None and lo - 1 < goal < hi + 1
        for art in (self._finish, self._finish_pole, self._finish_txt):
            art.set_visible(show_fin)
        if show_fin:
            uf = goal - x
            self._finish.set_extent((uf, uf + 0.3, -0.6, 0))
            top = self._track.get_ylim()[1]
            self._finish_pole.set_data([uf, uf], [0, top - 0.25])
            self._finish_txt.set_x(uf)

        w = self._hill_u + x / 3.0
        h = 0.32 + 0.14 * np.sin(w / 2.3) + 0.08 * np.sin(w / 0.9 + 1.0)
        self._hills.set_xy(np.vstack([np.column_stack([self._hill_u, h]),
                                      [[self._hill_u[-1], 0.0], [self._hill_u[0], 0.0]]]))

        # wheels: front rolls with x; back turns with omega_b when given (shows spin)
        if omega_b is None or self._t_prev is None or not t > self._t_prev:
            self._phi_b = x / self.R
        elif math.isfinite(omega_b):
            self._phi_b += omega_b * (t - self._t_prev)
        self._t_prev = t
        for line, uc, phi in ((self._spokes[0], _U_BACK, self._phi_b),
                              (self._spokes[1], _U_FRONT, x / self.R)):
            a = -phi + np.array([0.0, 2 * np.pi / 3, 4 * np.pi / 3])  # clockwise going +x
            r = 0.7 * _R_DRAW
            us = np.column_stack([uc + 0 * a, uc + r * np.cos(a), np.full(3, np.nan)]).ravel()
            ys = np.column_stack([_R_DRAW + 0 * a, _R_DRAW + r * np.sin(a),
                                  np.full(3, np.nan)]).ravel()
            line.set_data(us, ys)

        # read-outs
        self._t_speed.set_text(_fmt(None if v is None else 3.6 * v, ".1f"))
        self._vals["I"].set_text(_fmt(I, ".1f", " A"))
        self._vals["E"].set_text(_fmt(E, ".2f", " Wh"))
        self._vals["slip"].set_text(_fmt(None if slip_b is None else 100 * slip_b, ".1f", " %"))
        for key, val, full, spec, unit in (("V", V, V_max, ".1f", " V"),
                                           ("M", M, M_max, ".0f", " N·m")):
            text, bar = self._gauges[key]
            text.set_text(_fmt(val, spec, unit))
            f = val / full if val is not None and math.isfinite(val) else 0.0
            bar.set_width(min(max(f, 0.0), 1.0))


class CircuitRenderer(Renderer):
    """The circuit view: a top view of the track with the car and the lap driven so far, the
    elevation profile z(s) with the car on it, and the read-outs. Made by ``Renderer(...)``
    with a track; the readout needs s_lap."""

    def _build(self, fig, patches, Line2D):
        tr = self.track
        W, H = self.width, self.height
        dyn = self._dyn
        s = min(W / 600.0, H / 300.0)   # font scale
        lw = max(1.0, s)
        txt = {"color": _TEXT_C, "transform": fig.transFigure, "va": "center"}

        # header: format | lap | time, then a progress bar (distance, else time)
        self._t_format = dyn(fig.text(0.015, 0.955, "", ha="left", fontsize=10 * s,
                                      fontweight="bold", **txt))
        self._t_lap = dyn(fig.text(0.50, 0.955, "", ha="center", fontsize=10 * s,
                                   fontweight="bold", **txt))
        self._t_time = dyn(fig.text(0.985, 0.955, "", ha="right", fontsize=10 * s, **txt))
        self._progress_bar(fig, patches)

        # top view, north up, the same scale on both axes (limits set from the pixel box)
        ax = fig.add_axes(_MAP_BOX)
        ax.set_axis_off()
        bw, bh = _MAP_BOX[2] * W, _MAP_BOX[3] * H            # box [px]
        e, n = tr.east, tr.north
        margin = 12.0 * s                                      # [px] for the road and car
        de, dn = float(np.ptp(e)), float(np.ptp(n))
        ppm = min((bw - 2 * margin) / max(de, 1e-9), (bh - 2 * margin) / max(dn, 1e-9))
        ce, cn = 0.5 * (e.min() + e.max()), 0.5 * (n.min() + n.max())
        ax.set_xlim(ce - 0.5 * bw / ppm, ce + 0.5 * bw / ppm)
        ax.set_ylim(cn - 0.5 * bh / ppm, cn + 0.5 * bh / ppm)
        road = {"solid_capstyle": "round", "solid_joinstyle": "round"}
        ax.add_line(Line2D(e, n, color=_ROAD, lw=5.5 * s, zorder=1, **road))
        ax.add_line(Line2D(e, n, color="#f4f4f4", lw=0.5 * s, ls=(0, (3, 3)), zorder=2))
        # lap (start / finish) line across the road, and an arrow for the direction of travel
        h0 = float(tr.heading[0])
        half = 6.0 * s / ppm
        across = ([e[0] - half * math.sin(h0), e[0] + half * math.sin(h0)],
                  [n[0] + half * math.cos(h0), n[0] - half * math.cos(h0)])
        ax.add_line(Line2D(*across, color="#111", lw=3.2 * s, zorder=3))
        ax.add_line(Line2D(*across, color="white", lw=1.6 * s, zorder=3))
        sa = np.array([0.03, 0.03 + 30.0 * s / ppm / tr.length]) * tr.length
        sa = np.clip(sa, 0.0, tr.length)
        ha = np.interp(sa, tr.s, tr.heading)
        off = 11.0 * s / ppm                                   # left of the road [m]
        ea = np.interp(sa, tr.s, e) - off * np.sin(ha)
        na = np.interp(sa, tr.s, n) + off * np.cos(ha)
        ax.annotate("", xy=(ea[1], na[1]), xytext=(ea[0], na[0]), zorder=3,
                    arrowprops={"arrowstyle": "-|>", "color": _DIM_C, "lw": lw,
                                "shrinkA": 0, "shrinkB": 0, "mutation_scale": 8 * s})
        self._trail = dyn(ax.add_line(Line2D([], [], color=_TRAIL_C, lw=2.2 * s, zorder=4,
                                             **road)))
        self._car = dyn(ax.add_patch(patches.Polygon(np.zeros((4, 2)), closed=True, fc=_BODY_C,
                                                     ec="white", lw=0.8 * s, zorder=6)))
        L = _CAR_PX * s / ppm                                   # car marker [m], nose first
        self._car_shape = np.array([(0.6, 0.0), (-0.4, 0.42), (-0.2, 0.0), (-0.4, -0.42)]) * L

        # elevation profile z(s) over the lap
        pax = self._profile = fig.add_axes(_PROFILE_BOX)
        z0, z1 = float(tr.z.min()), float(tr.z.max())
        rng = max(z1 - z0, 0.5)
        self._z_lo = z0 - 0.12 * rng
        pax.set_xlim(0.0, tr.length)
        pax.set_ylim(self._z_lo, z1 + 0.25 * rng)
        pax.fill_between(tr.s, tr.z, self._z_lo, color="#c3dbc9", lw=0)
        pax.plot(tr.s, tr.z, color="#5b6b3a", lw=lw)
        pax.tick_params(labelsize=7 * s, length=2 * s, pad=1.5 * s, colors=_DIM_C)
        for side in ("top", "right"):
            pax.spines[side].set_visible(False)
        for side in ("left", "bottom"):
            pax.spines[side].set_color("#b8bfc6")
        fig.text(_PROFILE_BOX[0], _PROFILE_BOX[1] + _PROFILE_BOX[3] + 0.03,
                 "elevation z [m] along the lap s [m]", ha="left", fontsize=7.5 * s,
                 color=_DIM_C, transform=fig.transFigure, va="center")
        self._prof_line = dyn(pax.add_line(Line2D([], [], color=_BODY_C, lw=0.8 * s, ls=":",
                                                  zorder=4)))
        self._prof_dot = dyn(pax.add_line(Line2D([], [], marker="o", ms=5 * s, ls="none",
                                                 mfc=_BODY_C, mec="white", mew=0.8 * s,
                                                 zorder=5)))
        self._t_s = dyn(fig.text(_PROFILE_BOX[0] + _PROFILE_BOX[2],
                                 _PROFILE_BOX[1] + _PROFILE_BOX[3] + 0.03, "", ha="right",
                                 fontsize=7.5 * s, color=_TEXT_C, transform=fig.transFigure,
                                 va="center"))

        # read-outs: speed, then one row per value (time left and wind only when given)
        big = {"transform": fig.transFigure, "va": "baseline", "color": _TEXT_C}
        x0, x1 = 0.645, 0.985
        fig.add_artist(Line2D([0.625, 0.625], [0.04, 0.86], color=_RULE_C, lw=lw,
                              transform=fig.transFigure))
        fig.text(x0, 0.80, "speed", ha="left", fontsize=8 * s, **big | {"color": _DIM_C})
        self._t_speed = dyn(fig.text(0.845, 0.65, "", ha="right", fontsize=24 * s,
                                     fontweight="bold", **big))
        fig.text(0.855, 0.65, "km/h", ha="left", fontsize=10 * s, **big | {"color": _DIM_C})
        self._vals, self._labs = {}, {}
        rows = (("I", "current"), ("V", "voltage"), ("E", "energy"), ("left", "time left"),
                ("wind", "wind"))
        for (key, label), y in zip(rows, (0.51, 0.41, 0.31, 0.21, 0.11)):
            lab = fig.text(x0, y, label, ha="left", fontsize=8 * s, **big | {"color": _DIM_C})
            if key in ("left", "wind"):
                self._labs[key] = dyn(lab)
            self._vals[key] = dyn(fig.text(x1, y, "", ha="right", fontsize=11 * s,
                                           fontweight="bold", **big))

    def _update(self, readout):
        tr = self.track
        t, x = _checked(readout, REQUIRED_KEYS_TRACK)
        s = _lap_position(tr, readout)
        v, I, V, E = (_num(readout, k) for k in ("v", "I", "V", "E_batt_Wh"))
        goal, t_lim = _goal_and_limit(readout)
        wind = _num(readout, "wind_head")

        # header
        self._t_format.set_text(str(readout.get("format") or ""))
        self._t_lap.set_text(_lap_text(readout))
        self._t_time.set_text(f"t  {t:.1f} s" + (f" / {t_lim:g} s" if t_lim else ""))
        self._set_progress(t, x, goal, t_lim)

        # the car on the map, the lap so far behind it, and its place on the profile
        e, n = np.interp(s, tr.s, tr.east), np.interp(s, tr.s, tr.north)
        h = np.interp(s, tr.s, tr.heading)
        i = int(np.searchsorted(tr.s, s, side="right"))
        self._trail.set_data(np.append(tr.east[:i], e), np.append(tr.north[:i], n))
        rot = np.array([[math.cos(h), math.sin(h)], [-math.sin(h), math.cos(h)]])
        self._car.set_xy(self._car_shape @ rot + (e, n))
        z = float(np.interp(s, tr.s, tr.z))
        self._prof_dot.set_data([s], [z])
        self._prof_line.set_data([s, s], [self._z_lo, z])
        self._t_s.set_text(f"s  {s:.0f} / {tr.length:.0f} m")

        # read-outs
        self._t_speed.set_text(_fmt(None if v is None else 3.6 * v, ".1f"))
        self._vals["I"].set_text(_fmt(I, ".1f", " A"))
        self._vals["V"].set_text(_fmt(V, ".1f", " V"))
        self._vals["E"].set_text(_fmt(E, ".2f", " Wh"))
        for key, text in (("left", None if t_lim is None else _fmt(t_lim - t, ".1f", " s")),
                          ("wind", None if wind is None else _wind_text(wind))):
            self._labs[key].set_visible(text is not None)
            self._vals[key].set_visible(text is not None)
            self._vals[key].set_text(text or "")


class TextRenderer:
    """"human" without a window: a one-line read-out per frame on stdout (or ``stream``).

    Each frame rewrites the line in place ("\\r"); close() ends it with a newline. Takes the
    Renderer's keyword arguments (the drawing ones are unused; ``track`` is checked like
    the Renderer's) and paces like it. The line shows the lap when the readout gives one.
    """

    render_mode = "human"

    def __init__(self, *, stream=None, realtime=1.0, track=None, **_drawing):
        self.track = _check_track(track)
        self.stream = stream        # None: sys.stdout at each frame (follows redirection)
        self.realtime = realtime
        self._wall_prev = None
        self._width = 0             # length of the line on screen
        self._closed = False

    def render(self, readout):
        """Write the read-out line; returns None, as a "human" render does."""
        if self._closed:
            raise RuntimeError("TextRenderer.render() after close(); create a new one")
        line = text_readout(readout)
        out = self.stream or sys.stdout
        out.write("\r" + line.ljust(self._width))
        out.flush()
        self._width = len(line)
        self._wall_prev = _pace(self.realtime, self._wall_prev, float(readout["t"]))
        return None

    def close(self):
        """End the line; safe to call twice."""
        if not self._closed and self._width:
            (self.stream or sys.stdout).write("\n")
        self._closed = True


def text_readout(readout) -> str:
    """The read-out as one line: format, lap (when given), t, x, v, V, I, brake torque,
    battery energy."""
    t, x = _checked(readout)
    goal, t_lim = _num(readout, "distance_goal"), _num(readout, "time_limit")
    goal = f" / {goal:g}" if goal and math.isfinite(goal) and goal > 0 else ""
    t_lim = f" / {t_lim:g}" if t_lim and math.isfinite(t_lim) and t_lim > 0 else ""
    v = _num(readout, "v")
    lap = _lap_text(readout)
    parts = [str(readout.get("format") or "mvm-env"), *([lap] if lap else []),
             f"t {t:.1f}{t_lim} s",
             f"x {x:.1f}{goal} m", f"v {_fmt(v, '.2f', ' m/s')}",
             f"V {_fmt(_num(readout, 'V'), '.1f', ' V')}",
             f"I {_fmt(_num(readout, 'I'), '.0f', ' A')}",
             f"brake {_fmt(_num(readout, 'M_brake'), '.0f', ' N*m')}",
             f"E {_fmt(_num(readout, 'E_batt_Wh'), '.3f', ' Wh')}"]
    return "  ".join(parts)


def human_renderer(**kw):
    """"human": a Renderer window when a display and pygame (or a matplotlib GUI backend)
    are there, else a TextRenderer. Never raises for a missing display or library."""
    if _display_available()[0]:
        r = None
        try:
            r = Renderer("human", **kw)
            r._open_window()
            return r
        except (ImportError, RuntimeError):
            if r is not None:
                r.close()
    return TextRenderer(**kw)


def _checked(readout, required=REQUIRED_KEYS):
    """(t, x) of a readout, after checking it has the required keys and finite t, x."""
    if not isinstance(readout, dict):
        raise TypeError(f"readout = {readout!r}: must be a dict with keys {required}")
    missing = [k for k in required if k not in readout]
    if missing:
        raise ValueError(f"readout is missing {missing}; required keys: {required}")
    t, x = _num(readout, "t"), _num(readout, "x")
    for key, val in (("t", t), ("x", x)):
        if val is None or not math.isfinite(val):
            raise ValueError(f"readout[{key!r}] = {val!r}: must be a finite number")
    return t, x


def _check_track(track):
    """The track for the circuit view (None: the side view); a clear error for other types."""
    if track is None:
        return None
    from .track import Track
    if not isinstance(track, Track):
        shown = repr(track)
        shown = shown if len(shown) <= 60 else shown[:57] + "..."
        raise TypeError(f"track = {shown} ({type(track).__name__}): must be a "
                        "mvm_env.track.Track, e.g. mvm_env.track.builtin('silesia_ring_2025') "
                        "or mvm_env.track.get_track(name_or_file), or None for the side view")
    return track


def _goal_and_limit(readout):
    """(distance_goal, time_limit) of a readout; inf / nan / <= 0 mean none, like None."""
    goal, t_lim = _num(readout, "distance_goal"), _num(readout, "time_limit")
    goal = goal if goal is not None and math.isfinite(goal) and goal > 0 else None
    t_lim = t_lim if t_lim is not None and math.isfinite(t_lim) and t_lim > 0 else None
    return goal, t_lim


def _lap_position(track, readout):
    """readout['s_lap'] on the track [m]: modulo the length (closed), clamped (open)."""
    s = _num(readout, "s_lap")
    if s is None or not math.isfinite(s):
        raise ValueError(f"readout['s_lap'] = {s!r}: must be a finite number (distance into "
                         "the lap [m])")
    if track.closed:
        return float(np.mod(s, track.length))
    return min(max(s, 0.0), track.length)


def _lap_text(readout):
    """ "lap 3 / 11" (laps given), "lap 3", or "" when the readout has no lap."""
    lap, laps = _num(readout, "lap"), _num(readout, "laps")
    if lap is None:
        return ""
    text = f"lap {_fmt(lap, '.0f')}"
    if laps is not None and math.isfinite(laps) and laps > 0:
        text += f" / {laps:.0f}"
    return text


def _wind_text(w):
    """Head wind > 0, tail wind < 0 [m/s]."""
    if not math.isfinite(w):
        return "n/a"
    return f"{abs(w):.1f} m/s" + (" head" if w > 0 else " tail" if w < 0 else "")


def _pace(realtime, prev, t):
    """Wait so that shown time runs at ``realtime`` x simulated time; the new (wall, sim)."""
    now = time.perf_counter()
    if realtime and prev is not None and t > prev[1]:
        wait = (t - prev[1]) / realtime - (now - prev[0])
        if wait > 0:
            time.sleep(min(wait, 1.0))
            now = time.perf_counter()
    return (now, t)


def _segments(u, y0, y1):
    """Vertical segments at u from y0 to y1 as one NaN-separated polyline."""
    n = len(u)
    us = np.column_stack([u, u, np.full(n, np.nan)]).ravel()
    ys = np.tile([y0, y1, np.nan], n)
    return us, ys


def _example_readout(t_show=9.9):
    """Readout of the default car in a 100 m sprint at full voltage, at t_show [s]."""
    from .simulate import simulate
    tel = simulate(t_show, 50.9, record_dt=0.01)
    return {"t": tel.t[-1], "x": tel.x[-1], "v": tel.v[-1], "I": tel.I[-1], "V": tel.V[-1],
            "M_brake": 0.0, "E_batt_Wh": tel.E_batt[-1] / 3600.0, "distance_goal": 100.0,
            "time_limit": None, "format": "Sprint", "omega_b": tel.omega_b[-1],
            "slip_b": tel.slip_b[-1]}


def _example_circuit_readout(track, t_show=460.0, voltage=17.3, laps=11):
    """Readout of the default car at a constant ``voltage`` on ``track``, at t_show [s].

    The race around it (``laps`` laps at the circuit formats' pace, Shell Eco-marathon Europe
    2025's 11 laps of Silesia Ring in 2100 s) and the 1.5 m/s head wind are illustrative:
    the run itself has no wind.
    """
    from .simulate import simulate
    from .tasks import Circuit
    from .track import get_track
    rule = Circuit()
    v_pace = rule.pace_laps * get_track(rule.track).length / rule.pace_time
    time_limit = laps * track.length / v_pace
    tel = simulate(t_show, voltage, track=track, record_dt=1.0)
    return {"t": tel.t[-1], "x": tel.x[-1], "v": tel.v[-1], "I": tel.I[-1], "V": tel.V[-1],
            "M_brake": 0.0, "E_batt_Wh": tel.E_batt[-1] / 3600.0,
            "distance_goal": laps * track.length, "time_limit": time_limit,
            "format": track.name, "lap": int(tel.lap[-1]) + 1, "laps": laps,
            "s_lap": float(tel.s[-1]), "wind_head": 1.5}


def save_example(path="render_example.png", track=None, **renderer_kw):
    """Write one rgb_array frame to path: without a track, the default car's 100 m sprint
    (near the line, side view); with ``track`` (a Track, builtin name or track file), the
    circuit view of the default car cruising at 17.3 V in its third lap."""
    from matplotlib.image import imsave
    if track is None:
        readout = _example_readout()
    else:
        from .track import get_track
        track = get_track(track)
        readout = _example_circuit_readout(track)
    r = Renderer("rgb_array", track=track, **renderer_kw)
    try:
        imsave(path, r.render(readout))
    finally:
        r.close()
    return path


def main(argv=None):
    """python -m mvm_env.render [OUT.png] [--track NAME_OR_FILE]: write an example frame."""
    import argparse
    ap = argparse.ArgumentParser(prog="python -m mvm_env.render",
                                 description="Write an example rgb_array frame as a PNG.")
    ap.add_argument("out", nargs="?", default=None,
                    help="output PNG (default render_example.png, or render_circuit.png "
                         "with --track)")
    ap.add_argument("--track", default=None,
                    help="circuit view on this track: a builtin (silesia_ring_2025) or a "
                         "track file; default: the side view of a 100 m sprint")
    args = ap.parse_args(argv)
    out = args.out or ("render_example.png" if args.track is None else "render_circuit.png")
    print("wrote", save_example(out, track=args.track))
    return 0


if __name__ == "__main__":   # python -m mvm_env.render [out.png] [--track NAME]
    sys.exit(main())
