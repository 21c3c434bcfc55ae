// What the runtime knows of linear dynamics: the roots of a polynomial, for blocks that report
// their eigenvalues (KnownModes::eigenvalues), which the builder checks against the solver's step.
#pragma once

#include <complex>
#include <span>
#include <vector>

namespace blockflow {

/// Roots of s^n + c_1 s^(n-1) + ... + c_n, for c = (c_1, ..., c_n): the eigenvalues of its
/// companion matrix, computed for the polynomial in s / rho, rho = max |c_i|^(1/i), whose
/// coefficients are at most 1 (so that coefficients near the limits of a double do not overflow).
std::vector<std::complex<double>> polynomial_roots(std::span<const double> c);

}  // namespace blockflow
