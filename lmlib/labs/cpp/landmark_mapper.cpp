// The lesson's landmark mapper with known poses, in C++17 with Eigen.
//
// For each scan in order and each measurement of the scan in order: find the
// landmark nearest in Mahalanobis distance; if its d^2 is within the gate,
// update it with the EKF (Joseph-form covariance), otherwise start a new
// landmark at g(x, z) with covariance sigma0^2 I.
//
// Input and output are the CSV files of lmlib.scenario (format described
// there and in the book's appendix).
//
//   g++ -std=c++17 -O2 -I/usr/include/eigen3 landmark_mapper.cpp \
//       -o landmark_mapper
//   ./landmark_mapper [--plain] scenario.csv map.csv
//
// --plain uses the lesson's (I - K H) Sigma covariance update instead of the
// Joseph form, to measure how little the choice changes the map.

#include <Eigen/Dense>

#include <cmath>
#include <cstdio>
#include <fstream>
#include <iomanip>
#include <iostream>
#include <limits>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

namespace lm {

using Eigen::Matrix2d;
using Eigen::Vector2d;
using Eigen::Vector3d;  // a pose (x, y, theta)

struct Scenario {
    std::vector<Vector3d> poses;
    // (r, bearing) per measurement
    std::vector<std::vector<Vector2d>> scans;
    Matrix2d R = Matrix2d::Zero();
    double gate = 0.0;
    double sigma0 = 0.0;
};

struct Landmark {
    Vector2d mu;
    Matrix2d Sigma;
    int count = 1;
};

struct Map {
    std::vector<Landmark> landmarks;
    // landmark index per measurement
    std::vector<std::vector<int>> associations;
};

enum class CovarianceUpdate { Joseph, Plain };

// Wrap into [-pi, pi): the same arithmetic as numpy's mod, so that both
// sides round identically.
double wrapAngle(double a) {
    const double twoPi = 2.0 * M_PI;
    double r = std::fmod(a + M_PI, twoPi);
    // fmod keeps the dividend's sign; mod wants [0, 2 pi)
    if (r < 0.0) r += twoPi;
    r -= M_PI;
    return r >= M_PI ? r - twoPi : r;
}

// Everything the gate and the update need about one (landmark,
// measurement) pair.
struct Innovation {
    Vector2d y;   // z - h(x, mu), bearing wrapped
    Matrix2d H;   // dh/dm at mu
    Matrix2d S;   // H Sigma H^T + R
    double d2;    // y^T S^-1 y
};

Innovation innovate(const Landmark& lm, const Vector3d& pose,
                    const Vector2d& z, const Matrix2d& R) {
    const Vector2d d = lm.mu - pose.head<2>();
    const double q = d.squaredNorm();
    Innovation in;
    // a mean on the sensor cannot be observed by range and bearing
    if (q == 0.0) {
        in.d2 = std::numeric_limits<double>::infinity();
        return in;
    }
    const double r = std::sqrt(q);
    in.y << z(0) - r,
            wrapAngle(z(1) - std::atan2(d.y(), d.x()) + pose(2));
    in.H << d.x() / r, d.y() / r,
           -d.y() / q, d.x() / q;
    const Matrix2d S = in.H * lm.Sigma * in.H.transpose() + R;
    in.S = 0.5 * (S + S.transpose());
    in.d2 = in.y.dot(in.S.llt().solve(in.y));
    return in;
}

void update(Landmark& lm, const Innovation& in, const Matrix2d& R,
            CovarianceUpdate form) {
    // closed-form 2x2 inverse
    const Matrix2d K = lm.Sigma * in.H.transpose() * in.S.inverse();
    const Matrix2d IKH = Matrix2d::Identity() - K * in.H;
    const Matrix2d Sigma =
        form == CovarianceUpdate::Joseph
            ? Matrix2d(IKH * lm.Sigma * IKH.transpose()
                       + K * R * K.transpose())
            : Matrix2d(IKH * lm.Sigma);
    lm.mu += K * in.y;
    lm.Sigma = form == CovarianceUpdate::Joseph
                   ? Matrix2d(0.5 * (Sigma + Sigma.transpose()))
                   : Sigma;
    ++lm.count;
}

Landmark initialise(const Vector3d& pose, const Vector2d& z, double sigma0) {
    const double heading = pose(2) + z(1);
    Landmark lm;
    lm.mu << pose(0) + z(0) * std::cos(heading),
             pose(1) + z(0) * std::sin(heading);
    lm.Sigma = sigma0 * sigma0 * Matrix2d::Identity();
    return lm;
}

Map mapLandmarks(const Scenario& sc, CovarianceUpdate form) {
    Map map;
    for (std::size_t k = 0; k < sc.poses.size(); ++k) {
        const Vector3d& pose = sc.poses[k];
        std::vector<int>& chosen = map.associations.emplace_back();
        for (const Vector2d& z : sc.scans[k]) {
            int best = -1;
            Innovation bestIn;
            bestIn.d2 = std::numeric_limits<double>::infinity();
            for (std::size_t i = 0; i < map.landmarks.size(); ++i) {
                Innovation in =
                    innovate(map.landmarks[i], pose, z, sc.R);
                // strict: a tie keeps the lower index
                if (in.d2 < bestIn.d2) {
                    best = static_cast<int>(i);
                    bestIn = in;
                }
            }
            if (best >= 0 && bestIn.d2 <= sc.gate) {
                update(map.landmarks[best], bestIn, sc.R, form);
            } else {
                map.landmarks.push_back(
                    initialise(pose, z, sc.sigma0));
                best = static_cast<int>(map.landmarks.size()) - 1;
            }
            chosen.push_back(best);
        }
    }
    return map;
}

// ------------------------------------------------------- the CSV files

class ParseError : public std::runtime_error {
public:
    ParseError(int line, const std::string& what)
        : std::runtime_error("scenario line " + std::to_string(line)
                             + ": " + what) {}
};

std::vector<std::string> splitFields(const std::string& line) {
    std::vector<std::string> fields;
    std::stringstream ss(line);
    for (std::string f; std::getline(ss, f, ',');) fields.push_back(f);
    return fields;
}

double toDouble(const std::string& s, int line) {
    std::size_t used = 0;
    double x = 0.0;
    try {
        x = std::stod(s, &used);
    } catch (const std::exception&) {
        used = 0;
    }
    if (used == 0 || used != s.size() || !std::isfinite(x))
        throw ParseError(line, "not a finite number: '" + s + "'");
    return x;
}

int toInt(const std::string& s, int line) {
    std::size_t used = 0;
    int v = 0;
    try {
        v = std::stoi(s, &used);
    } catch (const std::exception&) {
        used = 0;
    }
    if (used == 0 || used != s.size())
        throw ParseError(line, "not an integer: '" + s + "'");
    return v;
}

Scenario readScenario(std::istream& in) {
    Scenario sc;
    bool haveFormat = false, haveR = false, haveGate = false,
         haveSigma0 = false;
    int lineNo = 0;
    for (std::string line; std::getline(in, line);) {
        ++lineNo;
        if (!line.empty() && line.back() == '\r') line.pop_back();
        if (line.empty() || line[0] == '#') continue;
        const std::vector<std::string> f = splitFields(line);
        auto need = [&](std::size_t n) {
            if (f.size() != n)
                throw ParseError(lineNo, "'" + f[0] + "' needs "
                                     + std::to_string(n) + " fields");
        };
        if (!haveFormat) {
            if (f.size() != 3 || f[0] != "format"
                || f[1] != "lmlib-scenario" || f[2] != "1")
                throw ParseError(lineNo,
                                 "expected 'format,lmlib-scenario,1'");
            haveFormat = true;
        } else if (f[0] == "R") {
            need(5);
            sc.R << toDouble(f[1], lineNo), toDouble(f[2], lineNo),
                    toDouble(f[3], lineNo), toDouble(f[4], lineNo);
            haveR = true;
        } else if (f[0] == "gate") {
            need(2);
            sc.gate = toDouble(f[1], lineNo);
            haveGate = true;
        } else if (f[0] == "sigma0") {
            need(2);
            sc.sigma0 = toDouble(f[1], lineNo);
            haveSigma0 = true;
        } else if (f[0] == "pose") {
            need(5);
            if (toInt(f[1], lineNo) != static_cast<int>(sc.poses.size()))
                throw ParseError(lineNo, "poses out of order");
            sc.poses.emplace_back(toDouble(f[2], lineNo),
                                  toDouble(f[3], lineNo),
                                  toDouble(f[4], lineNo));
            sc.scans.emplace_back();
        } else if (f[0] == "z") {
            need(5);
            const int k = toInt(f[1], lineNo);
            if (k < 0 || k >= static_cast<int>(sc.scans.size()))
                throw ParseError(lineNo, "z before its pose");
            sc.scans[k].emplace_back(toDouble(f[2], lineNo),
                                     toDouble(f[3], lineNo));
        } else {
            throw ParseError(lineNo, "unknown record '" + f[0] + "'");
        }
    }
    if (!haveFormat || !haveR || !haveGate || !haveSigma0)
        throw std::runtime_error("scenario lacks one of the format, R, "
                                 "gate or sigma0 records");
    return sc;
}

void writeMap(std::ostream& out, const Map& map) {
    // 17 significant digits read back to the same double
    out << std::setprecision(17);
    out << "format,lmlib-map,1\n"
        << "scans," << map.associations.size() << '\n';
    for (std::size_t i = 0; i < map.landmarks.size(); ++i) {
        const Landmark& lm = map.landmarks[i];
        out << "landmark," << i << ',' << lm.mu(0) << ',' << lm.mu(1)
            << ',' << lm.Sigma(0, 0) << ',' << lm.Sigma(0, 1)
            << ',' << lm.Sigma(1, 0) << ',' << lm.Sigma(1, 1)
            << ',' << lm.count << '\n';
    }
    for (std::size_t k = 0; k < map.associations.size(); ++k)
        for (std::size_t j = 0; j < map.associations[k].size(); ++j)
            out << "assoc," << k << ',' << j << ','
                << map.associations[k][j] << '\n';
}

}  // namespace lm

int main(int argc, char** argv) {
    std::vector<std::string> args(argv + 1, argv + argc);
    lm::CovarianceUpdate form = lm::CovarianceUpdate::Joseph;
    if (!args.empty() && args.front() == "--plain") {
        form = lm::CovarianceUpdate::Plain;
        args.erase(args.begin());
    }
    if (args.size() != 2) {
        std::cerr << "usage: landmark_mapper [--plain] "
                     "scenario.csv map.csv\n";
        return 2;
    }
    try {
        std::ifstream in(args[0]);
        if (!in) throw std::runtime_error("cannot open " + args[0]);
        const lm::Map map =
            lm::mapLandmarks(lm::readScenario(in), form);
        std::ofstream out(args[1]);
        if (!out) throw std::runtime_error("cannot write " + args[1]);
        lm::writeMap(out, map);
        std::cout << map.landmarks.size() << " landmarks\n";
    } catch (const std::exception& e) {
        std::cerr << "landmark_mapper: " << e.what() << '\n';
        return 1;
    }
    return 0;
}
