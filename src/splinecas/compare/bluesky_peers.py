"""BlueSky's own conflict detection and resolution as peers (``pip install 'splinecas[peers]'``).

BlueSky (the ``bluesky-simulator`` package, TU Delft) is the open air-traffic simulator whose
airborne separation assurance (ASAS) methods DAA research compares against. This module calls
*its* functions, unchanged, on the encounter's states; nothing of BlueSky is copied here:

- detection: :meth:`bluesky.traffic.asas.StateBased.detect` (straight-line projection of every
  pair, a cylinder ``rpz`` x ``+-hpz``, a look-ahead time);
- resolution: :meth:`bluesky.traffic.asas.MVP.resolve` (Modified Voltage Potential, Hoekstra
  et al.; its default horizontal heading + speed mode), ``bluesky.plugins.asas.eby.Eby.resolve``
  and ``bluesky.plugins.asas.ssd.SSD.resolve`` (solution-space diagram; needs ``pyclipper``).

How they are called without BlueSky's simulator
-----------------------------------------------
BlueSky's methods read the traffic through attributes (``lat``, ``lon``, ``alt``, ``trk``,
``gs``, ``gseast``, ``gsnorth``, ``vs``, ``tas``, ``hdg``, ``perf.vmin``, ``ap.trk``, ...) of
the objects they are given, so each decision builds a small traffic object (:class:`_Traffic`)
for the ownship (index 0, id ``"OWN"``) and the observed intruders, and calls ``detect`` and
``resolve`` on it; the resolution object is created without BlueSky's global simulator
(``__new__`` plus the attributes its ``__init__`` would set from BlueSky's settings: the
resolution margins ``resofach = resofacv = 1.05`` of BlueSky's shipped
``resources/default.cfg`` (``asas_marh``, ``asas_marv``; the code's fallback is 1.01), no
priority rules). No ``bluesky.init`` and no global ``traf``.

- Positions: splinecas's ``x`` is east and ``y`` north (right-handed, ``z`` up), mapped to
  latitude/longitude about (0, 0) on BlueSky's 6,371 km sphere, so its flat-earth
  ``kwikqdrdist`` gives back the local distances to better than 1e-6 relative. (SSD uses the
  WGS-84 ``qdrdist``: distances within 0.6 %, which moves a velocity obstacle's half-angle by
  as much.) Track ``trk`` = 90 deg - heading, in degrees clockwise from north.
- The protected zone: BlueSky's zone is a cylinder; the splinecas zone of radius ``R`` is a
  sphere, contained in the cylinder ``rpz = R``, ``hpz = R``, which is used.
- Speeds: ``perf.vmin`` / ``vmax`` are the aircraft's airspeed limits; ``perf.vsmin`` /
  ``vsmax`` the vertical speeds at the flight-path limits. In calm air ``tas = gs`` and
  ``hdg = trk``. In wind, ``gs``, ``trk``, ``gseast``, ``gsnorth`` are the ground velocities
  (the ownship's from its navigation state, the intruders' as reported), and ``tas`` / ``hdg``
  their horizontal velocity relative to the air with the ownship's wind estimate (ground
  minus wind), as BlueSky's own traffic keeps them (``traffic.py``: ground = air + wind);
  the route command's ``ap.tas`` is likewise the airspeed that flies it.
- ``ap`` (the autopilot's own targets) is the route-following command at that time.
- Eby and SSD read ``conf.rpz`` as one number (written when BlueSky's zone was a global
  setting); BlueSky 1.1.1 stores it per aircraft, which makes both fail with more than one
  aircraft (``if discrim < 0`` on an array; a boolean-mask assignment of the wrong size). They
  get the zone radius as a scalar; MVP, which indexes ``conf.rpz[[i, j]]``, gets the array.
- When to stop resolving: BlueSky's ``ConflictResolution.resumenav`` reads the global
  ``bluesky.traf``, so its rule is re-implemented here (:meth:`BlueSkyResolution._still_active`):
  a resolved pair stays active until it is past its closest approach (relative position .
  relative velocity > 0), not in horizontal loss of separation and not "bouncing" (tracks
  within 30 deg and closer than ``rpz * resofach``); as in BlueSky, between conflicts the last
  resolution is held (``resolve`` runs only while some pair is in conflict).
- When BlueSky is not called: BlueSky's detection projects every pair (ownship and
  intruders, and intruders among themselves) in straight lines and flags a conflict only if
  the pair's horizontal closest approach is inside the zone and the pair enters it within
  the look-ahead, not in the past. A pair is certainly clear when, with a margin of 10 m +
  1 % of its distance ``d`` (for BlueSky's flat-earth distances), it is outside the zone and
  (a) cannot close the gap within the look-ahead at its relative speed, or (b) is already
  past its closest approach, or (c) its straight-line closest approach
  (:func:`~splinecas.compare.methods.closest_approach_linear`) is outside the zone. When
  every pair is clear BlueSky's detection would return no conflict, so the decision is the
  one it gives without conflicts (resume or hold, below) without calling it (``prefilter``;
  a test checks the bound against BlueSky's ``detect`` itself, and that runs with and
  without it are the same). BlueSky still decides every possible conflict.
- What is flown: the resolution's track, ground speed and vertical speed / altitude
  (``newtrack, newgs, newvs, alt``) as a :class:`~splinecas.compare.methods.Command`; the
  autopilot of :mod:`splinecas.compare.loop` flies it.
"""

from __future__ import annotations

import contextlib
import io
import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from types import SimpleNamespace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..aircraft import AircraftParams
from .methods import Command, Observation, own_velocity

__all__ = ["BLUESKY_METHODS", "BlueSkyResolution", "bluesky_available", "bluesky_version"]

BLUESKY_METHODS = ("MVP", "EBY", "SSD")
"""BlueSky resolution methods this module can call."""

EARTH_RADIUS_M = 6371000.0
"""BlueSky's Earth radius (``bluesky.tools.aero.Rearth``), m."""

_OWN = "OWN"


def _quiet_import(name: str) -> Any:
    """Import a BlueSky module without its import-time prints (performance-model banners)."""
    import importlib

    with contextlib.redirect_stdout(io.StringIO()):
        return importlib.import_module(name)


def bluesky_available(method: str = "MVP") -> str | None:
    """None when BlueSky's ``method`` can be called here, else why not (one line).

    Parameters
    ----------
    method : str
        ``"MVP"``, ``"EBY"`` or ``"SSD"``.
    """
    try:
        _classes(method)
    except ImportError as exc:
        return f"{type(exc).__name__}: {exc}"
    return None


def bluesky_version() -> str | None:
    """The installed ``bluesky-simulator`` version, or None."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("bluesky-simulator")
    except PackageNotFoundError:
        return None


def _classes(method: str) -> tuple[type, Any]:
    """BlueSky's resolution class for ``method`` and its ``StateBased`` detection class."""
    if method not in BLUESKY_METHODS:
        raise ValueError(f"method: expected one of {', '.join(BLUESKY_METHODS)}, got {method!r}")
    statebased = _quiet_import("bluesky.traffic.asas.statebased")
    if method == "MVP":
        cls = _quiet_import("bluesky.traffic.asas.mvp").MVP
    elif method == "EBY":
        cls = _quiet_import("bluesky.plugins.asas.eby").Eby
    else:
        import pyclipper  # noqa: F401  (SSD prints and fails later without it)

        cls = _quiet_import("bluesky.plugins.asas.ssd").SSD
    return cls, statebased.StateBased


@contextlib.contextmanager
def _quiet_numerics() -> Any:
    """Silence BlueSky's numerical warnings: MVP's unused vertical term divides 0 by 0 in level
    flight; ``np.asmatrix`` and ``np.row_stack`` are deprecated."""
    with warnings.catch_warnings(), np.errstate(all="ignore"):
        warnings.simplefilter("ignore")
        yield


def _resolver(cls: type, n: int, margin: float = 1.05) -> Any:
    """An instance of BlueSky's resolution class without BlueSky's simulator."""
    obj = cls.__new__(cls)
    obj.swprio = False
    obj.priocode = ""
    obj.resofach = margin                  # bluesky settings asas_marh
    obj.resofacv = margin                  # asas_marv
    obj.swresohoriz = True                 # MVP's defaults (horizontal: heading + speed)
    obj.swresospd = False
    obj.swresohdg = False
    obj.swresovert = False
    obj.noresoac = np.zeros(n, dtype=bool)
    obj.resooffac = np.zeros(n, dtype=bool)
    return obj


@dataclass
class BlueSkyResolution:
    """A BlueSky ASAS method (detection + resolution) as an avoidance method.

    Parameters
    ----------
    method : str
        ``"MVP"``, ``"EBY"`` or ``"SSD"``.
    aircraft : AircraftParams
        The ownship (speed and vertical-speed limits for BlueSky's ``perf``).
    lookahead_s : float
        Conflict-detection look-ahead, s (BlueSky's default is 300 s for airliners at 5 NM;
        60 s here, for a 150 m zone and closing speeds of 10-65 m/s).
    route : callable or None
        ``route(t_s, own_state) -> Command``: the route command, given to BlueSky as the
        autopilot's targets (``ap.trk``, ``ap.tas``, ``selalt``); None: the current state.
    name : str
        Row name (default: the method in lower case).
    margin : float
        BlueSky's resolution margin ``resofach`` (and ``resofacv``): the zone is resolved to
        ``margin * rpz`` (1.05, BlueSky's ``default.cfg``).
    prefilter : bool
        Skip BlueSky's detection when no pair can enter a zone within the look-ahead
        (module notes; the same decisions, faster).
    """

    method: str
    aircraft: AircraftParams
    lookahead_s: float = 60.0
    route: Any = None
    name: str = ""
    margin: float = 1.05
    prefilter: bool = True
    _cls: Any = field(default=None, init=False, repr=False)
    _detect: Any = field(default=None, init=False, repr=False)
    _pairs: set[str] = field(default_factory=set, init=False, repr=False)
    _last: Command | None = field(default=None, init=False, repr=False)

    def __post_init__(self) -> None:
        self.method = str(self.method).upper()
        self._cls, statebased = _classes(self.method)
        self._detect = statebased.detect
        if not self.name:
            self.name = self.method.lower()
        if not (isinstance(self.lookahead_s, (int, float)) and self.lookahead_s > 0):
            raise ValueError(f"lookahead_s: expected a positive number, got {self.lookahead_s!r}")

    # ---------------------------------------------------------------------------------------
    def traffic(self, t_s: float, own_state: NDArray[np.float64],
                intruders: Sequence[Observation],
                wind_mps: NDArray[np.float64] | None = None) -> SimpleNamespace:
        """The BlueSky traffic object of this decision (ownship first), SI units and degrees.

        Parameters
        ----------
        t_s : float
            Time, s.
        own_state : ndarray, shape (6,)
            The ownship's navigation state (ground-relative angles and speed).
        intruders : sequence of Observation
            What the ownship is told.
        wind_mps : ndarray, shape (3,), optional
            The ownship's wind estimate, m/s (None: calm air).
        """
        n = 1 + len(intruders)
        pos = np.empty((n, 3))
        vel = np.empty((n, 3))
        pos[0] = own_state[:3]
        vel[0] = own_velocity(own_state)
        for j, ob in enumerate(intruders, start=1):
            pos[j] = ob.position_m
            vel[j] = ob.velocity_mps
        gs = np.hypot(vel[:, 0], vel[:, 1])
        trk = np.degrees(np.arctan2(vel[:, 0], vel[:, 1])) % 360.0
        lim = self.aircraft.limits
        vs_max = lim.speed_mps[1] * math.sin(lim.flight_path_rad[1])
        vs_min = lim.speed_mps[1] * math.sin(lim.flight_path_rad[0])
        tas, hdg = gs.copy(), trk.copy()
        wind = None if wind_mps is None else np.asarray(wind_mps, dtype=float)
        if wind is not None:
            air = vel[:, :2] - wind[None, :2]
            tas = np.hypot(air[:, 0], air[:, 1])
            hdg = np.degrees(np.arctan2(air[:, 0], air[:, 1])) % 360.0
        ap_trk, ap_tas, ap_vs, sel = trk.copy(), tas.copy(), vel[:, 2].copy(), pos[:, 2].copy()
        if self.route is not None:
            cmd = self.route(t_s, own_state)
            ap_trk[0] = (90.0 - math.degrees(cmd.heading_rad)) % 360.0
            ap_tas[0] = cmd.speed_mps
            if wind is not None:
                ap_tas[0] = math.hypot(cmd.speed_mps * math.cos(cmd.heading_rad) - wind[0],
                                       cmd.speed_mps * math.sin(cmd.heading_rad) - wind[1])
            ap_vs[0] = cmd.vertical_speed_mps
            if cmd.altitude_m is not None:
                sel[0] = cmd.altitude_m
        return SimpleNamespace(
            ntraf=n, id=[_OWN, *(ob.id for ob in intruders)],
            lat=np.degrees(pos[:, 1] / EARTH_RADIUS_M), lon=np.degrees(pos[:, 0] / EARTH_RADIUS_M),
            alt=pos[:, 2].copy(), trk=trk, hdg=hdg, gs=gs, tas=tas,
            gseast=vel[:, 0].copy(), gsnorth=vel[:, 1].copy(), vs=vel[:, 2].copy(),
            selalt=sel, position_m=pos,
            perf=SimpleNamespace(vmin=np.full(n, lim.speed_mps[0]),
                                 vmax=np.full(n, lim.speed_mps[1]),
                                 vsmin=np.full(n, vs_min), vsmax=np.full(n, vs_max)),
            ap=SimpleNamespace(trk=ap_trk, tas=ap_tas, vs=ap_vs, alt=sel.copy()))

    def detect(self, traf: SimpleNamespace, radius_m: NDArray[np.float64]) -> SimpleNamespace:
        """BlueSky's state-based detection on ``traf``: its conflict database as an object."""
        n = traf.ntraf
        rpz = np.asarray(radius_m, dtype=float)
        dtlook = np.full(n, float(self.lookahead_s))
        with _quiet_numerics():
            (confpairs, lospairs, inconf, tcpamax, qdr, dist, dcpa, tcpa,
             tlos) = self._detect(None, traf, traf, rpz, rpz.copy(), dtlook)
        scalar = self.method in ("EBY", "SSD")
        return SimpleNamespace(confpairs=confpairs, lospairs=lospairs, inconf=inconf,
                               tcpamax=tcpamax, qdr=qdr, dist=dist, dcpa=dcpa, tcpa=tcpa,
                               tLOS=tlos, rpz=float(rpz.max()) if scalar else rpz,
                               hpz=float(rpz.max()) if scalar else rpz.copy(),
                               dtlookahead=dtlook)

    def resolve(self, traf: SimpleNamespace, conf: SimpleNamespace) -> Command:
        """BlueSky's resolution for the ownship (index 0) as a Command."""
        resolver = _resolver(self._cls, traf.ntraf, self.margin)
        with _quiet_numerics():
            newtrk, newgs, newvs, alt = resolver.resolve(conf, traf, traf)
        trk0 = float(np.asarray(newtrk).reshape(-1)[0])
        gs0 = float(np.asarray(newgs).reshape(-1)[0])
        vs0 = float(np.asarray(newvs).reshape(-1)[0])
        alt0 = float(np.asarray(alt).reshape(-1)[0])
        level = alt0 if abs(alt0) < 1e4 else None          # Eby's +-1e5: no level-off
        return Command(math.radians(90.0 - trk0), gs0, vs0, level)

    def clear_of_conflicts(self, own_state: NDArray[np.float64],
                           intruders: Sequence[Observation]) -> bool:
        """True when no pair of aircraft (ownship and intruders, all pairs) can enter a zone
        within the look-ahead, whatever BlueSky's straight projections (module notes): then
        BlueSky's detection finds no conflict and no loss of separation.

        Parameters
        ----------
        own_state : ndarray, shape (6,)
            The ownship's navigation state.
        intruders : sequence of Observation
            What the ownship is told.
        """
        # plain floats: a handful of pairs, called every decision
        v_own = own_velocity(own_state)
        tracks = [(float(own_state[0]), float(own_state[1]), float(v_own[0]), float(v_own[1]),
                   max((ob.radius_m for ob in intruders), default=0.0))]
        tracks += [(float(ob.position_m[0]), float(ob.position_m[1]), float(ob.velocity_mps[0]),
                    float(ob.velocity_mps[1]), float(ob.radius_m)) for ob in intruders]
        horizon = float(self.lookahead_s)
        for a in range(len(tracks)):
            xa, ya, ua, va, ra = tracks[a]
            for b in range(a + 1, len(tracks)):
                xb, yb, ub, vb, rb = tracks[b]
                rx, ry, wx, wy = xb - xa, yb - ya, ub - ua, vb - va
                d = math.hypot(rx, ry)
                zone = max(ra, rb) + 10.0 + 0.01 * d
                if d <= zone:
                    return False
                speed2 = wx * wx + wy * wy
                if d - zone > math.sqrt(speed2) * horizon:      # (a) out of reach
                    continue
                closing = -(rx * wx + ry * wy)
                if closing <= 0.0:                               # (b) past closest approach
                    continue
                tcpa = closing / speed2
                if math.hypot(rx + wx * tcpa, ry + wy * tcpa) > zone:   # (c) passes wide
                    continue
                return False
        return True

    def _still_active(self, traf: SimpleNamespace, radius: NDArray[np.float64]) -> bool:
        """BlueSky's resumenav rule for the ownship's resolved pairs (see the module notes)."""
        active = False
        done = set()
        for ident in self._pairs:
            if ident not in traf.id:
                done.add(ident)
                continue
            j = traf.id.index(ident)
            d = traf.position_m[j, :2] - traf.position_m[0, :2]
            vrel = np.array([traf.gseast[j] - traf.gseast[0], traf.gsnorth[j] - traf.gsnorth[0]])
            past_cpa = float(d @ vrel) > 0.0
            rpz = float(max(radius[0], radius[j]))
            hdist = float(np.linalg.norm(d))
            dtrk = (traf.trk[0] - traf.trk[j] + 180.0) % 360.0 - 180.0
            bouncing = abs(dtrk) < 30.0 and hdist < rpz * self.margin
            if not past_cpa or hdist < rpz or bouncing:
                active = True
            else:
                done.add(ident)
        self._pairs -= done
        return active

    def decide(self, t_s: float, own_state: NDArray[np.float64],
               intruders: Sequence[Observation],
               wind_mps: NDArray[np.float64] | None = None) -> Command | None:
        """Detect with BlueSky, resolve with BlueSky while in conflict, resume as BlueSky does.

        ``own_state`` is the ownship's navigation state, ``wind_mps`` its wind estimate (3,),
        m/s, or None in calm air; the command is BlueSky's track, ground speed and vertical
        speed (or level-off altitude)."""
        if len(intruders) == 0:
            self._pairs.clear()
            return None
        skip = self.prefilter and self.clear_of_conflicts(own_state, intruders)
        if skip and not self._pairs:
            return None
        traf = self.traffic(t_s, own_state, intruders, wind_mps)
        radius = np.array([max((ob.radius_m for ob in intruders), default=0.0),
                           *(ob.radius_m for ob in intruders)])
        if not skip and (conf := self.detect(traf, radius)).confpairs:
            self._last = self.resolve(traf, conf)
            self._pairs.update(b for a, b in conf.confpairs if a == _OWN)
        if not self._pairs or not self._still_active(traf, radius):
            return None
        return self._last
