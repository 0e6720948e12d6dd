// Distribution functions shared by the estimators' checks and the tests.
#pragma once

namespace chambercal {

// Regularized incomplete gamma functions for a > 0, x >= 0 (NaN otherwise):
// P(a, x) = gamma(a, x) / Gamma(a) and Q(a, x) = 1 - P(a, x), each from the
// series where x < a + 1 and from Lentz's continued fraction otherwise
// (Numerical Recipes 6.2): relative accuracy about 1e-14, and no loss for a
// tiny Q (a p-value far in the tail).
double RegularizedGammaP(double a, double x);
double RegularizedGammaQ(double a, double x);

// P(X >= chi2) for X chi-square distributed with dof degrees of freedom.
double ChiSquareUpperTail(double chi2, double dof);

}  // namespace chambercal
