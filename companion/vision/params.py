"""Tuning of the vision pipeline. Every size is relative to the image, so that one set of
parameters works at any resolution without intrinsics."""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class VisionParams:
    """Knobs of ``companion.vision.detect``; the defaults are tuned on QVGA renders and
    scale with the image (``ref_width_px`` is the width the pixel sizes below refer to).

    Line candidates (the paper's pipeline, on the image downscaled to about
    ``work_width_px``): grayscale, Gaussian blur, a thin-ridge map (morphological
    top-hat and black-hat), Canny edges kept only next to a ridge (the two edges of a
    wire), standard Hough transform, peaks grouped into lines. Each candidate is then
    measured on the full-resolution image by its cross profile (``profile_*``).
    """

    #: Wider images are downscaled (INTER_AREA) to this width before anything else and
    #: the results scaled back: a 4K frame's wires are still a pixel or more at 640
    #: (and the cost stays that of a VGA frame). Narrower images are used as they are.
    max_width_px: int = 640
    #: Narrower images are upscaled (INTER_LINEAR) to this width first, likewise (a 1 px
    #: wire of a 128 px frame is measured as the 2-3 px one of a QVGA frame). 0: off.
    min_width_px: int = 320
    #: Acquisition on an image wider than max_width_px whose best line at that width is
    #: wider than fine_trigger_width_frac of it (a pole, a painted band, a kerb: a
    #: conductor at a safe inspection distance is a pixel or two at 640): the search
    #: runs again at up to fine_width_px (the image's own width if less), where a thin
    #: wire the downscaling blended into grass or foliage keeps its contrast, and its
    #: lines are taken if its best one is thin. Not where no line was found at all:
    #: a frame already reported on keeps its false-alarm rate (on wire-free crops of
    #: the TTPLA frames at 3840 px, searching again where nothing was found raised it
    #: from 0.70 to 0.82). 0: off.
    fine_width_px: int = 960
    fine_trigger_width_frac: float = 0.0125
    work_width_px: int = 160
    blur_ksize: int = 3
    #: Top-hat kernel side in work pixels: ridges narrower than this respond fully.
    ridge_kernel_px: int = 7
    #: Ridge threshold: mean + k * std of the ridge map, at least this many grey levels.
    ridge_k_std: float = 2.0
    ridge_min_grey: float = 3.0
    hough_theta_deg: float = 1.0
    #: Hough votes needed, as a fraction of the work image's shorter side.
    hough_votes_frac: float = 0.3
    max_hough_peaks: int = 40
    max_candidates: int = 8
    #: Multi-scale ridge candidates (``ridges``) added to the Hough's without a prior:
    #: Hessian scales (px of the processed image, not scaled with it), ridge centre
    #: pixels (non-maximum suppression across the ridge) among the strongest fraction
    #: of each polarity vote within +-ridge_vote_tol_deg of their own orientation (a
    #: 1 px line's Hessian orientation is a few degrees off on its staircase); a peak
    #: needs ridge_votes_frac of the shorter side. Off: ``ridge_candidates=False``.
    ridge_candidates: bool = True
    ridge_sigmas_px: tuple[float, ...] = (1.0, 2.0, 4.0)
    ridge_top_frac: float = 0.03
    ridge_min_strength: float = 0.4
    ridge_vote_tol_deg: float = 5.0
    ridge_votes_frac: float = 0.25
    ridge_max_peaks: int = 8
    #: Where the Hough finds no line of min_confidence, the ridge strength is taken on
    #: each colour plane (the strongest) instead of on grey (three times the cost: the
    #: renderer's frames, whose conductor the Hough finds, never pay it).
    ridge_colour_planes: bool = True
    #: Line-integral candidates (``radon``): every ridge centre pixel of at least
    #: radon_min_strength votes; a line needs a vote excess of radon_min_z (a z-score
    #: against its direction's median vote rate) over a chord of radon_min_chord_frac
    #: of the shorter side. Searched where nothing else found a line, judged by the
    #: learned scorer (``scorer``), whose weights were trained with the values here
    #: (after a change: ``python -m companion.vision.train_scorer``). Off: False.
    radon_candidates: bool = True
    radon_min_strength: float = 0.5
    radon_min_z: float = 6.0
    radon_min_chord_frac: float = 0.4
    radon_max_peaks: int = 6
    #: Where the Hough or the ridge search did find a line (acquisition), the
    #: line-integral search's strongest lines that none of their candidates covers join
    #: them as candidates, judged like them (cross profile, hand-written confidence,
    #: judge): at most radon_cross_lines, at most radon_cross_per_direction within
    #: radon_cross_direction_tol_deg of one another (``radon.diverse_lines``: a road's
    #: parallel markings and kerbs take every slot of the other searches, and a faint
    #: wire in another direction none). Only thin lines (a cross-profile width of at
    #: most radon_cross_max_width_px at the reference width) over one surface (an edge
    #: rim of at most radon_cross_max_rim) are taken. 0: off.
    radon_cross_lines: int = 4
    radon_cross_per_direction: int = 2
    radon_cross_direction_tol_deg: float = 5.0
    radon_cross_max_width_px: float = 2.0
    radon_cross_max_rim: float = 1.0
    #: On a colour image the line-integral search runs on its chroma too
    #: (``radon.chroma_plane``: a grey conductor over coloured ground is a DARK line in
    #: it, whatever its brightness), its dark lines measured there. Off: False.
    radon_chroma: bool = True
    #: At most this many of the chroma plane's lines are measured (its best z): the
    #: conductors are its most prominent lines where it shows them at all, and every
    #: further try is one more chance of a false alarm (2..6 found the same wires on the
    #: tuning half of the Yetgin-Gerek frames).
    radon_chroma_max_peaks: int = 3
    #: Chroma's floor on the brightest channel: (max - min) / max(max, floor) x 255,
    #: so that a near-black pixel's few grey levels of sensor noise are not a colour.
    radon_chroma_floor: float = 48.0
    #: Line-integral evidence (``profiles.integral_evidence``) of those candidates: a
    #: station every integral_pitch_px, at most integral_max_stations.
    integral_pitch_px: float = 3.0
    integral_max_stations: int = 120

    # Cross profile, in pixels of a ``ref_width_px`` wide image (scaled with the width).
    ref_width_px: int = 320
    profile_stations: int = 24
    profile_half_range_px: float = 14.0
    profile_max_width_px: float = 11.0
    #: A tracked fit whose line turned from the line measured (one end moved this much
    #: more than the other, px at the reference width) is measured again along its own
    #: line (``lines._refit_moved``); 0 turns it off.
    profile_refit_px: float = 1.0
    #: A ridge may change polarity along its line (a mid-grey conductor crossing from
    #: light ground to dark): where each polarity holds a run of at least
    #: profile_flip_min_stations stations, each change costing profile_flip_cost times
    #: the ridge's median contrast, and the two runs' cores differ in grey level by at
    #: most profile_flip_core_frac of the smaller run's contrast (a conductor keeps its
    #: shade; ``line_kernels.ridge_profiles``), the stations keep their own polarity
    #: and the fit is mixed (``ProfileFit.mixed``). 0 stations: off.
    profile_flip_min_stations: int = 4
    profile_flip_cost: float = 3.0
    profile_flip_core_frac: float = 0.5
    profile_gap_px: float = 1.0
    profile_flank_px: float = 3.0
    #: Where a reported conductor ends (``profiles.conductor_extent``): a fine station
    #: every extent_pitch_px (at the reference width), an end where a window of
    #: extent_window of them inward is at least extent_min_frac conductor-like.
    extent_pitch_px: float = 1.0
    extent_window: int = 16
    extent_min_frac: float = 0.75

    # Confidence terms (see lines.py): saturating ramps lo..hi.
    snr_lo: float = 2.5
    snr_hi: float = 6.0
    coverage_lo: float = 0.35
    coverage_hi: float = 0.75
    #: RMS residual of the ridge centres about the fitted line (px at ref width).
    residual_hi_px: float = 1.0
    residual_lo_px: float = 3.0
    #: A dark line whose colour is the background's darkened uniformly (chromaticity
    #: kept) is a shadow: spread of the per-channel core/background ratios below
    #: shadow_spread_lo is fully shadow-like, above shadow_spread_hi not at all.
    shadow_spread_lo: float = 0.12
    shadow_spread_hi: float = 0.35
    shadow_max_ratio: float = 0.9
    shadow_penalty: float = 0.85
    #: Factor 1 - paint_penalty * paint_score on a line more saturated than the ground
    #: beside it (a yellow road marking; a conductor is grey metal or black).
    paint_penalty: float = 0.7
    #: Factor 1 - marking_penalty * marking_score on a bright band whose cross profile
    #: is a plateau (``paint``: FWHM over edge rise from marking_plateau_lo, fully at
    #: marking_plateau_hi), measured on the image at most marking_width_px wide over
    #: +-marking_half_range_px (at that width) of the line; only bands of FWHM up to
    #: marking_max_fwhm_frac of the width (``paint.marking_score``).
    marking_penalty: float = 0.75
    marking_plateau_lo: float = 2.3
    marking_plateau_hi: float = 2.7
    marking_width_px: int = 960
    marking_half_range_px: float = 16.0
    #: Bands wider (FWHM) than this fraction of the image width are not tested. 0.012
    #: while the renderer drew its conductors as flat bands (7 px, 2.2 % of QVGA at the
    #: inspection height, which the test took for paint); its conductors are shaded
    #: cylinders now, a peak at any range, and the street world's 4 cm markings (6 px,
    #: 1.9 %) beside the wire are tested. Real photographs: the same figures at 0.012
    #: and 0.03 (``evaluate`` on tests/data/real_photos).
    marking_max_fwhm_frac: float = 0.03
    #: A band that crosses surfaces is spared (paint lies on one road): the ground
    #: beside it changes along it (``lines.surface_changes``: the smaller side's median
    #: CIELAB distance between stations, L* in grey levels) by marking_cross_side_lo
    #: (not spared) .. _hi (fully), and by marking_cross_ratio_lo .. _hi times its
    #: core's own change (at least 2 levels). The TTPLA car park's white cables: sides
    #: 18-47, cores 1-3; white lane lines on one road: sides 1.4-9, cores 2-3; a road's
    #: white edge line through a pole's shade and the sun: side 11, core 2.4 (clipped
    #: paint keeps one colour in the sun: hence lo above it).
    marking_cross_side_lo: float = 12.0
    marking_cross_side_hi: float = 20.0
    marking_cross_ratio_lo: float = 3.0
    marking_cross_ratio_hi: float = 6.0
    #: Yellow paint (``paint.yellow_score``): the core's CIELAB b* above the flanks' by
    #: marking_yellow_lo (no penalty) .. _hi (factor 1 - paint_penalty), and itself
    #: marking_yellow_core_lo .. _hi (grey metal is near 0, yellow paint 20 or more).
    marking_yellow_lo: float = 9.0
    marking_yellow_hi: float = 15.0
    marking_yellow_core_lo: float = 12.0
    marking_yellow_core_hi: float = 18.0
    #: Edge rim (``lines.edge_rim``, acquisition only): how much the ground on one side
    #: of a line differs from the other side's, a few widths out, over the line's own
    #: contrast. A wire lies over one surface (same ground both sides); the edge of a
    #: structure (a parapet, a kerb, a pole's shaded side, a painted band's border)
    #: separates two. Factor 1 - rim_penalty * ramp(rim, rim_lo, rim_hi); 0 turns it off.
    rim_penalty: float = 1.0
    rim_lo: float = 3.0
    rim_hi: float = 10.0
    #: A steady border (``lines.side_steadiness``): a line whose sides, a little farther
    #: out, differ the same way along its whole length (the difference's mean over its
    #: standard error, from rim_steady_z_lo: no penalty, to rim_steady_z_hi: the full
    #: factor 1 - rim_steady_penalty; 0, or rim_penalty 0, turns it off), whatever its edge rim from
    #: rim_steady_min (0: any), is likely a border: a kerb's top or its shaded gap, a
    #: road's edge, a parapet, a pole's side; a wire over textured ground (rocks, crops)
    #: has sides that differ at random from station to station. Measured on candidates
    #: of at least min_confidence (tools/make_wire_crops.py's 124 crops of 1280 px of
    #: the TTPLA samples at 640 px, the 20 wire-free crops, the Yetgin-Gerek 100): z over
    #: 8 for 0-3 % of the wires' candidates, 20-35 % of the others'. A factor, not a
    #: veto: a wire lying right along such a border (over a road's edge, touching a
    #: field's: the renderer's two_conductors world) looks the same, and must stay
    #: reported (ranked after wires over one ground); the full factor leaves a line of
    #: confidence 0.6 (min_confidence / (1 - penalty)) or more reported.
    rim_steady_penalty: float = 0.5
    rim_steady_min: float = 0.0
    rim_steady_z_lo: float = 8.0
    rim_steady_z_hi: float = 12.0
    #: Factor on a dark line parallel to a confident bright one (a shadow's partner):
    #: below min_confidence, so that such a line is never reported on its own merit.
    shadow_partner_factor: float = 0.25
    #: A shadow's caster, or the bright line that makes parallel dark lines its
    #: shadows, has at least this fraction of their (or the best line's) confidence.
    explain_min_ratio: float = 0.5
    #: Factor on a band whose both edges are wires of the other polarity (a gap).
    gap_factor: float = 0.1
    #: Factor on a ridge with at least texture_min_ridges ridges of at least half its
    #: contrast (same width and polarity) beside it in its cross profile, on both sides
    #: (below min_confidence: a texture line is never reported, nor a shadow's caster).
    texture_min_ridges: int = 2
    texture_factor: float = 0.25
    #: Factor on a line whose footprint (``lines.footprint_px``) is under lo or over 1/lo
    #: times the best line's, or whose core is over 1/lo times the best's (the
    #: conductors of one span: one cable at one distance). The footprint is where the
    #: cross profile differs from the ground by at least footprint_frac of the line's
    #: contrast.
    width_ratio_lo: float = 0.4
    width_mismatch_factor: float = 0.4
    footprint_frac: float = 0.25
    #: Lines more than this far from the best line's direction are not a conductor of
    #: the same span (conductors are nearly parallel).
    parallel_tol_deg: float = 8.0
    nonparallel_factor: float = 0.6
    #: Ranking: confidence minus this times the line's distance from the image centre
    #: (as a fraction of the half diagonal): the vehicle flies over its conductor.
    centre_weight: float = 0.25
    #: Confidences above this rank alike (then the more central line first).
    rank_confidence_cap: float = 0.8
    min_confidence: float = 0.3
    max_lines: int = 4
    #: At acquisition (no prior) the learned judge (``judge``, weights in
    #: ``line_judge.json``) vetoes candidates (their confidence the smaller of the
    #: hand-written one and its probability). Off: the hand-written confidence alone.
    judge: bool = True

    #: A prior whose own fit reaches this confidence is taken without a Hough search.
    prior_accept_confidence: float = 0.7
    #: A dark prior the grey image does not confirm is measured on the chroma plane
    #: (where the acquisition's chroma search found it) before the strip's Hough.
    prior_chroma: bool = True
    # Tracking prior: search this far (fraction of image width) either side of it.
    prior_half_width_frac: float = 0.1
    prior_theta_deg: float = 8.0

    # Foreign objects, in a band along the best line.
    objects: bool = True
    #: The band is sampled at about this many pixels across the image's shorter side.
    object_band_rows: int = 60
    #: Band half width as a fraction of the image width.
    object_band_frac: float = 0.28
    #: A pixel is a seed above k times its column's texture level (at least
    #: max(min_diff, min_rel * background brightness)) of colour distance (sum over the
    #: channels) to its column's background colour (everything parallel to the line).
    object_k_mad: float = 4.5
    object_min_diff: float = 12.0
    object_min_rel: float = 0.18
    #: A pixel matches the background of any column within this many work pixels
    #: (rounded to band pixels).
    object_column_tol_px: int = 2
    #: Blob extent: above this times the band's median texture level (hysteresis low).
    object_k_mad_low: float = 2.5
    #: A blob needs this fraction of its pixels above the seed threshold.
    object_min_seed_frac: float = 0.25
    #: Object size limits as fractions of the image's shorter side (0.03 of QVGA: 7 px,
    #: a 5 cm object from 0.9 m; debris drawn at 0.6 of its 8 cm nominal size was missed
    #: at 0.04).
    object_min_frac: float = 0.03
    object_max_frac: float = 0.4
    object_min_fill: float = 0.3
    #: Pieces closer than this (fraction of the shorter side) count as one region for
    #: the maximum-size test.
    object_merge_frac: float = 0.02
    object_max_elongation: float = 4.0
    object_min_confidence: float = 0.6
    #: On the line: bbox within this (fraction of width) of the line, and the conductor
    #: hidden under the object over at least ``min_occlusion`` of the object's length.
    on_line_margin_frac: float = 0.01
    min_occlusion: float = 0.3
    #: The conductor is also hidden where its core's colour departs from the blend of
    #: the wire's and its flanks' colours by more than this fraction of its contrast.
    occlusion_residual_frac: float = 0.35

    def __post_init__(self) -> None:
        for name in ("max_width_px", "work_width_px", "ridge_kernel_px", "ridge_max_peaks",
                     "profile_stations", "max_lines",
                     "max_candidates", "max_hough_peaks", "ref_width_px", "radon_max_peaks",
                     "radon_chroma_max_peaks",
                     "integral_max_stations", "marking_width_px", "extent_window"):
            v = getattr(self, name)
            if not (isinstance(v, int) and v >= 1):
                raise ValueError(f"VisionParams.{name} must be a positive integer, got {v!r}")
        for name in ("radon_cross_lines", "radon_cross_per_direction"):
            v = getattr(self, name)
            if not (isinstance(v, int) and v >= 0):
                raise ValueError(f"VisionParams.{name} must be a non-negative integer, "
                                 f"got {v!r}")
        if not (self.radon_cross_max_width_px > 0.0 and self.radon_cross_max_rim >= 0.0):
            raise ValueError(f"VisionParams.radon_cross_max_width_px must be > 0 and "
                             f"radon_cross_max_rim >= 0, got "
                             f"{self.radon_cross_max_width_px}, {self.radon_cross_max_rim}")
        if not 0.0 < self.radon_cross_direction_tol_deg <= 90.0:
            raise ValueError(f"VisionParams.radon_cross_direction_tol_deg must be in "
                             f"(0, 90], got {self.radon_cross_direction_tol_deg}")
        if not (isinstance(self.fine_width_px, int) and self.fine_width_px >= 0):
            raise ValueError(f"VisionParams.fine_width_px must be a non-negative integer, "
                             f"got {self.fine_width_px!r}")
        if not 0.0 < self.fine_trigger_width_frac <= 1.0:
            raise ValueError(f"VisionParams.fine_trigger_width_frac must be in (0, 1], got "
                             f"{self.fine_trigger_width_frac}")
        if not (isinstance(self.min_width_px, int)
                and 0 <= self.min_width_px <= self.max_width_px):
            raise ValueError(f"VisionParams.min_width_px must be an integer in 0.."
                             f"max_width_px, got {self.min_width_px!r}")
        if not self.integral_pitch_px > 0.0:
            raise ValueError(f"VisionParams.integral_pitch_px must be positive, got "
                             f"{self.integral_pitch_px}")
        if not (self.extent_pitch_px > 0.0 and 0.0 <= self.extent_min_frac <= 1.0):
            raise ValueError(f"VisionParams.extent_pitch_px must be positive and "
                             f"extent_min_frac in [0, 1], got {self.extent_pitch_px}, "
                             f"{self.extent_min_frac}")
        if self.blur_ksize < 1 or self.blur_ksize % 2 == 0:
            raise ValueError(f"VisionParams.blur_ksize must be odd, got {self.blur_ksize}")
        for name, value in vars(self).items():
            if isinstance(value, float) and not math.isfinite(value):
                raise ValueError(f"VisionParams.{name} must be finite, got {value}")
        if not (isinstance(self.profile_flip_min_stations, int)
                and 0 <= self.profile_flip_min_stations <= self.profile_stations
                and self.profile_flip_cost >= 0.0 and self.profile_flip_core_frac >= 0.0):
            raise ValueError(f"VisionParams.profile_flip_min_stations must be an integer in "
                             f"0..profile_stations, profile_flip_cost and _core_frac >= 0, "
                             f"got {self.profile_flip_min_stations!r}, "
                             f"{self.profile_flip_cost!r}, {self.profile_flip_core_frac!r}")
        if self.profile_refit_px < 0.0:
            raise ValueError(f"VisionParams.profile_refit_px must be >= 0, got "
                             f"{self.profile_refit_px!r}")
        if not 0.0 < self.footprint_frac < 1.0:
            raise ValueError(f"VisionParams.footprint_frac must be in (0, 1), got "
                             f"{self.footprint_frac!r}")
        if not 0.0 <= self.rim_penalty <= 1.0:
            raise ValueError(f"VisionParams.rim_penalty must be in [0, 1], got "
                             f"{self.rim_penalty}")
        if not 0.0 <= self.rim_lo <= self.rim_hi:
            raise ValueError(f"VisionParams.rim_lo must be in 0..rim_hi, got "
                             f"{self.rim_lo}, {self.rim_hi}")
        if not (0.0 <= self.rim_steady_penalty <= 1.0 and self.rim_steady_min >= 0.0
                and 0.0 <= self.rim_steady_z_lo <= self.rim_steady_z_hi):
            raise ValueError(f"VisionParams.rim_steady_*: penalty must be in [0, 1], min >= 0 "
                             f"and 0 <= z_lo <= z_hi, got {self.rim_steady_penalty}, "
                             f"{self.rim_steady_min}, {self.rim_steady_z_lo}, "
                             f"{self.rim_steady_z_hi}")
        if not (0.0 <= self.marking_cross_side_lo <= self.marking_cross_side_hi
                and 0.0 <= self.marking_cross_ratio_lo <= self.marking_cross_ratio_hi):
            raise ValueError(f"VisionParams.marking_cross_*: need 0 <= lo <= hi, got "
                             f"side {self.marking_cross_side_lo}..{self.marking_cross_side_hi}"
                             f", ratio {self.marking_cross_ratio_lo}.."
                             f"{self.marking_cross_ratio_hi}")
        if not self.radon_chroma_floor >= 1.0:
            raise ValueError(f"VisionParams.radon_chroma_floor must be at least 1, got "
                             f"{self.radon_chroma_floor}")
        if not 0.0 <= self.min_confidence <= 1.0:
            raise ValueError(f"VisionParams.min_confidence must be in [0, 1], got "
                             f"{self.min_confidence}")

    def scale(self, width_px: int) -> float:
        """Pixel sizes above are multiplied by this for an image ``width_px`` wide."""
        return width_px / self.ref_width_px

    def downscale(self, width_px: int) -> int:
        """Integer factor from the image to the work image."""
        return max(1, round(width_px / self.work_width_px))
