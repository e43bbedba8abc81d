"""The paper's method as published, for comparison and reproduction.

=================  ===========================================================
``estimator``      the paper's estimator: each colour fraction inverted alone
``budget``         the error budget of a configuration (Eqs. 10-14, the bound)
``montecarlo``     the Section 3 Monte Carlo and the Fig. 8 signal sweep
``figures``        Figs. 3, 4, 6, 7 and 8
=================  ===========================================================
"""

from .estimator import PaperEstimate, paper_estimate

__all__ = ["PaperEstimate", "paper_estimate"]
