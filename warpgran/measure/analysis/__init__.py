"""From accumulated results to the paper's numbers, each with an uncertainty (numpy and scipy only).

One module per family: ``landscape`` (free pairs), ``forces`` (fixed pairs), ``formation``
(U(d), T_eff), ``profiles``, ``bed``, ``jumps``, with ``common`` (statistics, config lookups), and
``paper``, whose :func:`paper_numbers` computes every number of the paper's figures and Table I
from records (what :func:`warpgran.plot.render` draws); every name is importable from
``warpgran.analysis`` itself.

Input is a mapping of result names to arrays, laid out as :meth:`warpgran.observables.Measurement.results`
returns them (see :data:`warpgran.schema.REDUCTIONS` and ``docs/observables.md``): "stack"
results with one row per realisation (leading axis R, concatenated over all realisations of a
condition), "sum" results summed over realisations. The same functions therefore serve one
batch's ``results()`` and an ensemble read back from HDF5. The layouts (columns and bins) are
:mod:`warpgran.schema`'s; this module never imports warp.

Errors: a statistic of a time series is correlated in time, so its error comes from independent
realisations (delete-one-group jackknife over realisations, :func:`jackknife`) or from block
averages (:func:`block_mean_error`); fits are weighted least squares with absolute sigma
(:func:`weighted_lstsq`), so a parameter's error is the square root of the diagonal of
``(X^T C^-1 X)^-1``. Units: sigma_g, m0, tau (one tray period).
"""

from .bed import bed_by_phase, bed_energy_stats, bed_relaxation
from .common import block_mean_error, condition, config_value, jackknife, weighted_lstsq
from .forces import cos2_fit, force_curves, inverse_square_fit, pair_force_stats, ratio_error, threshold_linear_fit
from .formation import (angle_average, effective_temperature, effective_temperature_table, formation_energy,
                        log_density_at)
from .jumps import jump_distribution, jump_statistics, msd_curve, msd_exponent
from .landscape import (angle_window, coarsen_landscape, conditional_angular, contact_density, density_at_angle,
                        display_factor, fold_landscape, inverse_distance_fit, landscape_density, minus_log,
                        radial_density, radial_density_from_landscape)
from .order import (band_order, band_series, band_spacing, cluster_series, contact_clusters, growth,
                    pair_correlation, size_distribution, structure_factor)
from .paper import LANDSCAPE_MIN_COUNTS, b2_threshold, lambda_x, paper_numbers, record_condition, records_of
from .profiles import additivity, fold_outer, profile_excess, profile_strip, surface_distance

__all__ = ["LANDSCAPE_MIN_COUNTS", "additivity", "angle_average", "angle_window", "b2_threshold", "band_order",
           "band_series", "band_spacing", "cluster_series", "contact_clusters", "growth", "pair_correlation",
           "size_distribution", "structure_factor", "bed_by_phase",
           "bed_energy_stats", "bed_relaxation", "block_mean_error", "coarsen_landscape", "condition",
           "conditional_angular", "config_value", "contact_density", "cos2_fit", "density_at_angle",
           "display_factor", "effective_temperature", "effective_temperature_table", "fold_landscape", "fold_outer",
           "force_curves", "formation_energy", "inverse_distance_fit", "inverse_square_fit", "jackknife",
           "jump_distribution", "jump_statistics", "lambda_x", "landscape_density", "log_density_at", "minus_log",
           "msd_curve", "msd_exponent", "pair_force_stats", "paper_numbers", "profile_excess", "profile_strip",
           "radial_density", "radial_density_from_landscape", "ratio_error", "record_condition", "records_of",
           "surface_distance", "threshold_linear_fit", "weighted_lstsq"]
