"""Private helpers shared by the package's subpackages (not public API).

=================  ==============================================================
``files``          atomic outputs, input and output checks, the directory lock
``header``         FITS keywords in ``meta`` (case and HIERARCH aware)
``validation``     argument checks: Quantities with units, positive numbers
``warn``           `ColorCalWarning` attributed to the user's line of code
=================  ==============================================================
"""
