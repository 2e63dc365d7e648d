"""Scanners: Policies that produce action chunks from privileged perception.

* ``hybrid.HybridScanner`` and ``admittance.AdmittanceScanner`` — the classical scanners (atlas prior, image-based
  plane search), meant for the hybrid force/position and the QP admittance controllers;
* ``expert.ExpertScanner`` — the dataset's demonstrator: knows the subject's true plane, moves like a sonographer.
"""
