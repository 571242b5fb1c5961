"""mwip-fmi: the MWIP of Huang et al. (2010) and its sliding-mode controllers as FMI components.

The physics core (``params``, ``dynamics``, ``equilibria``, ``controllers``,
``disturbances``, ``plant``, ``reference``) has no FMI in it and imports only
numpy (scipy for the LQR design and the high-accuracy reference).
"""
__version__ = "0.1.0"
