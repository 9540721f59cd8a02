// ViSP peer of the clhbvs_ros benchmarks: vpDetectorAprilTag on the same
// rendered frames as the Python detectors, and vpHomography::DLT + computeDisplacement
// on the same 4-point sets as the core homography. Built and run by scripts/bench.sh;
// reads the files written by clhbvs_ros.bench.report, prints "key value..." lines.
//
// usage: visp_bench FRAME_DIR
//   FRAME_DIR/frames.txt      one line per frame: file name, then 8 numbers (true pixel
//                             coordinates u v of the 4 tag corners, any order)
//   FRAME_DIR/homography.txt  line 1: K (9 numbers, row-major); then one line per set:
//                             8 numbers of the reference pixels, 8 of the current ones
#include <visp3/core/vpImage.h>
#include <visp3/core/vpImagePoint.h>
#include <visp3/core/vpPixelMeterConversion.h>
#include <visp3/core/vpCameraParameters.h>
#include <visp3/detection/vpDetectorAprilTag.h>
#include <visp3/io/vpImageIo.h>
#include <visp3/vision/vpHomography.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <fstream>
#include <iostream>
#include <sstream>
#include <string>
#include <vector>

static double percentile(std::vector<double> v, double q) {
  if (v.empty()) return NAN;
  std::sort(v.begin(), v.end());
  size_t i = static_cast<size_t>(std::round(q * (v.size() - 1)));
  return v[i];
}

int main(int argc, char **argv) {
  if (argc != 2) {
    std::cerr << "usage: visp_bench FRAME_DIR" << std::endl;
    return 2;
  }
  const std::string dir = argv[1];
  using clk = std::chrono::steady_clock;

  // -- detection --------------------------------------------------------------------
  std::ifstream frames(dir + "/frames.txt");
  if (!frames) {
    std::cerr << "visp_bench: cannot read " << dir << "/frames.txt" << std::endl;
    return 2;
  }
  vpDetectorAprilTag detector(vpDetectorAprilTag::TAG_36h11);
  detector.setAprilTagNbThreads(1);
  detector.setAprilTagQuadDecimate(1.0);
  std::vector<double> times_ms, errors, du, dv;
  int n = 0, found = 0;
  std::string line;
  while (std::getline(frames, line)) {
    std::istringstream is(line);
    std::string name;
    double truth[4][2];
    if (!(is >> name)) continue;
    for (auto &c : truth) is >> c[0] >> c[1];
    vpImage<unsigned char> I;
    vpImageIo::read(I, dir + "/" + name);
    ++n;
    auto t0 = clk::now();
    bool ok = detector.detect(I);
    auto t1 = clk::now();
    times_ms.push_back(std::chrono::duration<double, std::milli>(t1 - t0).count());
    if (!ok || detector.getNbObjects() != 1) continue;
    ++found;
    std::vector<vpImagePoint> poly = detector.getPolygon(0);
    double sum = 0.0;
    for (auto &c : truth) {            // nearest detected corner (order-independent)
      double best = 1e9, bu = 0, bv = 0;
      for (auto &p : poly) {
        double eu = p.get_u() - c[0], ev = p.get_v() - c[1];
        double e = std::hypot(eu, ev);
        if (e < best) { best = e; bu = eu; bv = ev; }
      }
      sum += best;
      du.push_back(bu);
      dv.push_back(bv);
    }
    errors.push_back(sum / 4.0);
  }
  double mean_err = 0.0, mean_du = 0.0, mean_dv = 0.0;
  for (double e : errors) mean_err += e / errors.size();
  for (double e : du) mean_du += e / du.size();
  for (double e : dv) mean_dv += e / dv.size();
  // the same error after removing the mean offset (a pixel-centre convention)
  double mean_err_centred = 0.0;
  for (size_t i = 0; i < du.size(); ++i)
    mean_err_centred += std::hypot(du[i] - mean_du, dv[i] - mean_dv) / du.size();
  std::cout << "visp_version " << VISP_VERSION_MAJOR << "." << VISP_VERSION_MINOR << "."
            << VISP_VERSION_PATCH << "\n";
  std::cout << "detect_frames " << n << " " << found << "\n";
  std::cout << "detect_ms " << percentile(times_ms, 0.5) << " " << percentile(times_ms, 0.99)
            << "\n";
  std::cout << "corner_error_px " << mean_err << " " << mean_err_centred << "\n";
  std::cout << "corner_offset_px " << mean_du << " " << mean_dv << "\n";

  // -- homography ---------------------------------------------------------------------
  std::ifstream hf(dir + "/homography.txt");
  if (!hf) {
    std::cerr << "visp_bench: cannot read " << dir << "/homography.txt" << std::endl;
    return 2;
  }
  double K[9];
  for (double &k : K) hf >> k;
  vpCameraParameters cam(K[0], K[4], K[2], K[5]);
  std::vector<double> h_us;
  std::vector<double> xr(4), yr(4), xc(4), yc(4);
  double pr[8], pc[8];
  while (true) {
    for (double &v : pr) hf >> v;
    for (double &v : pc) hf >> v;
    if (!hf) break;
    auto t0 = clk::now();
    for (int i = 0; i < 4; ++i) {       // pixels to normalised coordinates, as ViSP expects
      vpPixelMeterConversion::convertPoint(cam, pr[2 * i], pr[2 * i + 1], xr[i], yr[i]);
      vpPixelMeterConversion::convertPoint(cam, pc[2 * i], pc[2 * i + 1], xc[i], yc[i]);
    }
    vpHomography c_H_r;
    vpHomography::DLT(xr, yr, xc, yc, c_H_r, true);
    vpRotationMatrix R;
    vpTranslationVector t;
    vpColVector nrm;
    c_H_r.computeDisplacement(R, t, nrm);
    auto t1 = clk::now();
    h_us.push_back(std::chrono::duration<double, std::micro>(t1 - t0).count());
  }
  std::cout << "homography_sets " << h_us.size() << "\n";
  std::cout << "homography_us " << percentile(h_us, 0.5) << " " << percentile(h_us, 0.99)
            << std::endl;
  return 0;
}
