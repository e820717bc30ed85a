// ViSP's model-based tracker over a frame folder from a known first pose:
// the peer that scripts/visp_peer.py measures waymark against.
//
//   track MODE CONFIG.xml MODEL.cao FRAMES_DIR N_FRAMES "tx ty tz tux tuy tuz" OUT.txt
//
// MODE is edges, klt or hybrid; the pose is ViSP's cMo (object to camera)
// as a translation and a theta-u rotation vector. OUT gets one line a
// frame, "frame tx ty tz tux tuy tuz track_ms", the time of track() alone;
// the whole run's time (frames read to poses written) goes to stdout.
#include <visp3/core/vpHomogeneousMatrix.h>
#include <visp3/core/vpTime.h>
#include <visp3/io/vpImageIo.h>
#include <visp3/mbt/vpMbGenericTracker.h>

#include <cstdio>
#include <fstream>
#include <sstream>
#include <string>

int main(int argc, char **argv) {
  if (argc != 8) {
    std::fprintf(stderr, "usage: track MODE CONFIG MODEL FRAMES N \"tx ty tz tux tuy tuz\" OUT\n");
    return 2;
  }
  const std::string mode = argv[1];
  int type = vpMbGenericTracker::EDGE_TRACKER;
  if (mode == "klt") type = vpMbGenericTracker::KLT_TRACKER;
  if (mode == "hybrid") type = vpMbGenericTracker::EDGE_TRACKER | vpMbGenericTracker::KLT_TRACKER;
  const int n = std::atoi(argv[5]);
  double p[6];
  std::istringstream(argv[6]) >> p[0] >> p[1] >> p[2] >> p[3] >> p[4] >> p[5];
  std::ofstream out(argv[7]);
  try {
    const double t0 = vpTime::measureTimeMs();
    // (ViSP 3.5: construct, then set the type; the constructor taking the
    // type leaves the KLT part without its image)
    vpMbGenericTracker tracker;
    tracker.setTrackerType(type);
    tracker.loadConfigFile(argv[2]);
    tracker.loadModel(argv[3]);
    vpImage<unsigned char> I;
    vpHomogeneousMatrix cMo(vpTranslationVector(p[0], p[1], p[2]), vpThetaUVector(p[3], p[4], p[5]));
    char name[4096];
    for (int f = 0; f < n; f++) {
      std::snprintf(name, sizeof name, "%s/%04d.png", argv[4], f);
      vpImageIo::read(I, name);
      double t = vpTime::measureTimeMs();
      if (f == 0) {
        tracker.initFromPose(I, cMo);
      } else {
        tracker.track(I);
      }
      t = vpTime::measureTimeMs() - t;
      tracker.getPose(cMo);
      vpTranslationVector tr = cMo.getTranslationVector();
      vpThetaUVector tu(cMo.getRotationMatrix());
      out << f << " " << tr[0] << " " << tr[1] << " " << tr[2] << " " << tu[0] << " " << tu[1] << " " << tu[2] << " "
          << t << "\n";
    }
    out.close();
    std::printf("%.3f\n", vpTime::measureTimeMs() - t0);
  } catch (const vpException &e) {
    std::fprintf(stderr, "ViSP: %s\n", e.getMessage());
    return 1;
  }
  return 0;
}
