"""The fit: λ(x) models, the samples every input gives, the nuisance terms, one driver.

=================  ==========================================================
``models``         the λ(x) families (one table) and the reference normaliser
``samples``        `Samples`: what every input kind gives the fit
``terms``          the expected counts and the nuisance terms plugging into them
``lm``             the one damped Gauss-Newton driver
``forward``        flux free at every column (profiled out)
``smooth_flux``    flux a smooth spline along the dispersion
``result``         `FitResult`
``options``        `FitOptions`: what the fit is told (estimator, model, flux, nuisances)
=================  ==========================================================
"""

from .options import FitOptions

__all__ = ["FitOptions"]
