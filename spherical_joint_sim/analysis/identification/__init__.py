"""Modal identification from time series with ARX / ARMAX / ARMA models (paper eq. 27-29).

Model (eq. 27a, with the input F_t and the output X_t of the paper)::

    X_t = sum_i a_i X_{t-i} + sum_j b_j F_{t-j} + A_t + sum_k c_k A_{t-k}

``arx`` drops the c_k, ``arma`` (output only, no input series) drops the b_j, ``ar`` drops both.
The characteristic roots of the AR part give the natural frequencies and damping ratios (eq. 28-29);
the order is scanned and chosen by an information criterion, and only poles that stabilise across
neighbouring orders are reported as modes.

The modules, each importing only modules listed before it:

* ``modes``: eq. 29 (``eq29``), ``Mode``, ``poles_to_modes``: from discrete poles to frequencies and
  damping ratios.
* ``series``: the series read in pieces (``Series``, ``SeriesStats``) and what sets the preprocessing:
  ``principal_direction``, the motion band (``motion_band``, ``band_edge``, ``welch_psd``),
  ``smooth_factor``.
* ``least_squares``: every order of the scan from one blocked QR factorisation (``_OrderScan``,
  ``_ls_scan``), BLAS on one thread (``one_blas_thread``).
* ``model``: ``ModalModel`` (eq. 27a: structure, preprocessing, Hannan-Rissanen passes, order choice,
  stabilisation) and its results (``ChannelFit``, ``ModalResults``).
* ``forcing``: what drove a record (``forcing_of``: the parameters' harmonic source or a narrow-band
  input spectrum, ``band_concentration``) and which poles sit on its lines (``Forcing.line_of``:
  harmonics and their aliases): forced lines, never natural modes.
* ``records``: a record (a Samples block, a recording, their pieces) surveyed and fitted
  (``RecordSurvey``, ``identify_record``).
* ``diagnosis``: why no mode stabilised, and what to do (``why_no_modes``).

Every public name of the single module this package was (and the private ``_ls_scan`` and
``_openblas_thread_controls`` the tests use) is importable from here. A module's settings (``PIECE``,
``ROW_BLOCK``, ``RTOL``, ...) are read in the module that defines them: change them there (e.g.
``least_squares.ROW_BLOCK``); setting the copy on this package changes nothing.
"""
from __future__ import annotations

from .modes import Mode, eq29, poles_to_modes
from .series import (PIECE, Series, SeriesStats, band_edge, motion_band, principal_direction, smooth_factor,
                     welch_nperseg, welch_psd)
from .least_squares import ROW_BLOCK, _ls_scan, _openblas_thread_controls, one_blas_thread
from .model import AXES, CRITERIA, STRUCTURES, ChannelFit, ModalModel, ModalResults
from .forcing import NARROW_BAND, Forcing, Line, band_concentration, forcing_of
from .records import RTOL, RecordSurvey, identify_record
from .diagnosis import FEW_CONTACTS, SHORT_RECORD, why_no_modes

__all__ = ["Mode", "ModalModel", "ModalResults", "Series", "RecordSurvey", "identify_record", "poles_to_modes",
           "eq29", "Forcing", "forcing_of"]
