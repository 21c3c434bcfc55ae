// The statistics of a metric over replicates (blockflow/study.hpp's Moments): moments in
// constant memory, and the Student t interval of the mean.
#include <algorithm>
#include <cmath>
#include <limits>

#include <boost/math/distributions/students_t.hpp>

#include "blockflow/study.hpp"

namespace blockflow::study {

void Moments::add(double v) {
  // In units of a power of two near the largest |value|, no finite values overflow the sums
  // (|v / scale| < 2); scaling by a power of two is exact, so where the plain sums neither
  // overflow nor underflow these are them to the last bit, scaled.
  int e = 0;
  std::frexp(v, &e);  // |v| < 2^e
  const double need = v == 0 ? 0 : std::ldexp(1.0, std::max(e - 1, -1022));
  if (n == 0) {
    scale = need > 0 ? need : 1;
    shift = lo = hi = v;  // sums about the first value: no cancellation of large ones
  } else if (need > scale) {
    const double r = scale / need;
    sum *= r;
    d1 *= r;
    d2 = d2 * r * r;
    scale = need;
  }
  ++n;
  lo = std::min(lo, v);
  hi = std::max(hi, v);
  const double x = v / scale, d = x - shift / scale;
  sum += x;
  d1 += d;
  d2 += d * d;
}

Statistics Moments::statistics() const {
  Statistics st;
  st.n = n;
  if (n == 0) return st;
  const auto count = static_cast<double>(n);
  // The mean lies between the smallest and the largest value (rounding could take a mean of
  // values near the largest double one step past it).
  st.mean = std::clamp(sum / count * scale, lo, hi);
  if (n < 2) {
    st.std = st.ci95_low = st.ci95_high = kRunNaN;
    return st;
  }
  st.std = std::sqrt(std::max(0.0, d2 - d1 * d1 / count) / (count - 1)) * scale;
  const boost::math::students_t t(count - 1);
  const double half =
      boost::math::quantile(boost::math::complement(t, 0.025)) * st.std / std::sqrt(count);
  st.ci95_low = st.mean - half;
  st.ci95_high = st.mean + half;
  return st;
}

Statistics statistics(const std::vector<double>& values) {
  Moments m;
  for (const double v : values)
    m.add(v);
  return m.statistics();
}

}  // namespace blockflow::study
