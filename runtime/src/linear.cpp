#include "blockflow/linear.hpp"

#include <algorithm>
#include <cmath>

#include <Eigen/Dense>

namespace blockflow {

std::vector<std::complex<double>> polynomial_roots(std::span<const double> c) {
  const auto n = static_cast<Eigen::Index>(c.size());
  // p(s) = rho^n q(s / rho), q(w) = w^n + sum c_i rho^-i w^(n-i): the roots of p are rho times
  // those of q, whose coefficients are at most 1 in magnitude.
  double rho = 0;
  for (std::size_t i = 0; i < c.size(); ++i)
    rho = std::max(rho, std::pow(std::abs(c[i]), 1.0 / static_cast<double>(i + 1)));
  if (!(rho > 0) || !std::isfinite(rho)) rho = 1;
  Eigen::MatrixXd C = Eigen::MatrixXd::Zero(n, n);
  double scale = 1;  // rho^-(j+1)
  for (Eigen::Index j = 0; j < n; ++j) {
    scale /= rho;
    C(0, j) = -c[static_cast<std::size_t>(j)] * scale;
  }
  for (Eigen::Index i = 1; i < n; ++i)
    C(i, i - 1) = 1;
  std::vector<std::complex<double>> roots;
  if (n == 0) return roots;
  Eigen::EigenSolver<Eigen::MatrixXd> es(C, /*computeEigenvectors=*/false);
  for (Eigen::Index i = 0; i < n; ++i)
    roots.push_back(es.eigenvalues()(i) * rho);
  return roots;
}

}  // namespace blockflow
