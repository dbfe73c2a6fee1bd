"""Verification of a generated package: compiled C against its CasADi functions and the SymPy
reference, and its timing budgets (Cortex-M4F under QEMU, callgrind)."""
