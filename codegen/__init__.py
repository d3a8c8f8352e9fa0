"""Code generation: CasADi functions translated from the sympy model -> C and rendered templates."""
