// The lesson's landmark mapper with known poses, in Java 17 with plain 2x2
// algebra.
//
// For each scan in order and each measurement of the scan in order: find the
// landmark nearest in Mahalanobis distance; if its d^2 is within the gate,
// update it with the EKF (Joseph-form covariance), otherwise start a new
// landmark at g(x, z) with covariance sigma0^2 I.
//
// Input and output are the CSV files of lmlib.scenario (format described
// there and in the book's appendix).
//
//   javac -d build LandmarkMapper.java
//   java -cp build LandmarkMapper scenario.csv map.csv

import java.io.BufferedWriter;
import java.io.IOException;
import java.io.PrintWriter;
import java.io.UncheckedIOException;
import java.nio.charset.StandardCharsets;
import java.nio.file.Files;
import java.nio.file.Path;
import java.util.ArrayList;
import java.util.List;

public final class LandmarkMapper {

    /** A column vector (a, b). */
    record Vec2(double a, double b) {
        Vec2 plus(Vec2 o) { return new Vec2(a + o.a, b + o.b); }
        double dot(Vec2 o) { return a * o.a + b * o.b; }
    }

    /** A 2x2 matrix [[a, b], [c, d]], immutable. */
    record Mat2(double a, double b, double c, double d) {
        static final Mat2 IDENTITY = new Mat2(1, 0, 0, 1);

        static Mat2 scaledIdentity(double s) { return new Mat2(s, 0, 0, s); }
        Mat2 plus(Mat2 o) {
            return new Mat2(a + o.a, b + o.b, c + o.c, d + o.d);
        }

        Mat2 minus(Mat2 o) {
            return new Mat2(a - o.a, b - o.b, c - o.c, d - o.d);
        }

        Mat2 scale(double s) { return new Mat2(s * a, s * b, s * c, s * d); }
        Mat2 transpose() { return new Mat2(a, c, b, d); }
        Mat2 symmetrised() { return plus(transpose()).scale(0.5); }

        Mat2 times(Mat2 o) {
            return new Mat2(a * o.a + b * o.c, a * o.b + b * o.d,
                            c * o.a + d * o.c, c * o.b + d * o.d);
        }

        Vec2 times(Vec2 v) {
            return new Vec2(a * v.a() + b * v.b(), c * v.a() + d * v.b());
        }

        Mat2 inverse() {
            double det = a * d - b * c;
            if (det == 0.0)
                throw new ArithmeticException("singular 2x2 matrix");
            return new Mat2(d / det, -b / det, -c / det, a / det);
        }
    }

    record Pose(double x, double y, double theta) {}

    record Scenario(List<Pose> poses, List<List<Vec2>> scans, Mat2 R,
                    double gate, double sigma0) {}

    /**
     * A landmark belief N(mu, sigma) that has absorbed {@code count}
     * measurements.
     */
    record Landmark(Vec2 mu, Mat2 sigma, int count) {}

    /**
     * What the gate and the update need about one (landmark, measurement)
     * pair.
     */
    record Innovation(Vec2 y, Mat2 H, Mat2 S, double d2) {}

    record LandmarkMap(List<Landmark> landmarks,
                       List<List<Integer>> associations) {}

    /** Wrap into [-pi, pi) with the same arithmetic as numpy's mod. */
    static double wrapAngle(double angle) {
        double twoPi = 2.0 * Math.PI;
        // Java's % keeps the dividend's sign
        double r = (angle + Math.PI) % twoPi;
        if (r < 0.0) r += twoPi;
        r -= Math.PI;
        return r >= Math.PI ? r - twoPi : r;
    }

    static Innovation innovate(Landmark lm, Pose pose, Vec2 z, Mat2 R) {
        double dx = lm.mu().a() - pose.x();
        double dy = lm.mu().b() - pose.y();
        double q = dx * dx + dy * dy;
        if (q == 0.0)
            return new Innovation(null, null, null,
                                  Double.POSITIVE_INFINITY);
        double r = Math.sqrt(q);
        Vec2 y = new Vec2(z.a() - r,
                wrapAngle(z.b() - Math.atan2(dy, dx) + pose.theta()));
        Mat2 H = new Mat2(dx / r, dy / r, -dy / q, dx / q);
        Mat2 S = H.times(lm.sigma()).times(H.transpose()).plus(R)
                .symmetrised();
        return new Innovation(y, H, S, y.dot(S.inverse().times(y)));
    }

    static Landmark update(Landmark lm, Innovation in, Mat2 R) {
        Mat2 K = lm.sigma().times(in.H().transpose())
                .times(in.S().inverse());
        Mat2 IKH = Mat2.IDENTITY.minus(K.times(in.H()));
        // Joseph form: a sum of two positive semi-definite terms, so
        // round-off cannot make it indefinite; equal to (I - K H) Sigma in
        // exact arithmetic.
        Mat2 sigma = IKH.times(lm.sigma()).times(IKH.transpose())
                .plus(K.times(R).times(K.transpose()));
        return new Landmark(lm.mu().plus(K.times(in.y())),
                            sigma.symmetrised(), lm.count() + 1);
    }

    static Landmark initialise(Pose pose, Vec2 z, double sigma0) {
        double heading = pose.theta() + z.b();
        Vec2 mu = new Vec2(pose.x() + z.a() * Math.cos(heading),
                           pose.y() + z.a() * Math.sin(heading));
        return new Landmark(mu, Mat2.scaledIdentity(sigma0 * sigma0), 1);
    }

    static LandmarkMap mapLandmarks(Scenario sc) {
        List<Landmark> landmarks = new ArrayList<>();
        List<List<Integer>> associations = new ArrayList<>();
        for (int k = 0; k < sc.poses().size(); k++) {
            Pose pose = sc.poses().get(k);
            List<Integer> chosen = new ArrayList<>();
            for (Vec2 z : sc.scans().get(k)) {
                int best = -1;
                Innovation bestIn = null;
                for (int i = 0; i < landmarks.size(); i++) {
                    Innovation in =
                            innovate(landmarks.get(i), pose, z, sc.R());
                    // strict: ties keep the lower index
                    if (bestIn == null || in.d2() < bestIn.d2()) {
                        best = i;
                        bestIn = in;
                    }
                }
                if (best >= 0 && bestIn.d2() <= sc.gate()) {
                    landmarks.set(best,
                            update(landmarks.get(best), bestIn, sc.R()));
                } else {
                    landmarks.add(initialise(pose, z, sc.sigma0()));
                    best = landmarks.size() - 1;
                }
                chosen.add(best);
            }
            associations.add(chosen);
        }
        return new LandmarkMap(landmarks, associations);
    }

    // --------------------------------------------------- the CSV files

    static Scenario readScenario(Path path) throws IOException {
        List<Pose> poses = new ArrayList<>();
        List<List<Vec2>> scans = new ArrayList<>();
        Mat2 R = null;
        Double gate = null, sigma0 = null;
        boolean formatSeen = false;
        List<String> lines =
                Files.readAllLines(path, StandardCharsets.UTF_8);
        for (int n = 1; n <= lines.size(); n++) {
            String line = lines.get(n - 1).strip();
            if (line.isEmpty() || line.startsWith("#")) continue;
            String[] f = line.split(",", -1);
            try {
                if (!formatSeen) {
                    if (!line.equals("format,lmlib-scenario,1"))
                        throw new IllegalArgumentException(
                                "expected 'format,lmlib-scenario,1'");
                    formatSeen = true;
                    continue;
                }
                switch (f[0]) {
                    case "R" -> R = new Mat2(num(f, 1, 5), num(f, 2, 5),
                                            num(f, 3, 5), num(f, 4, 5));
                    case "gate" -> gate = num(f, 1, 2);
                    case "sigma0" -> sigma0 = num(f, 1, 2);
                    case "pose" -> {
                        need(f, 5);
                        if (Integer.parseInt(f[1]) != poses.size())
                            throw new IllegalArgumentException(
                                    "poses out of order");
                        poses.add(new Pose(num(f, 2, 5), num(f, 3, 5),
                                           num(f, 4, 5)));
                        scans.add(new ArrayList<>());
                    }
                    case "z" -> {
                        need(f, 5);
                        int k = Integer.parseInt(f[1]);
                        if (k < 0 || k >= scans.size())
                            throw new IllegalArgumentException(
                                    "z before its pose");
                        scans.get(k).add(
                                new Vec2(num(f, 2, 5), num(f, 3, 5)));
                    }
                    default -> throw new IllegalArgumentException(
                            "unknown record '" + f[0] + "'");
                }
            } catch (IllegalArgumentException e) {
                // NumberFormatException included
                throw new IllegalArgumentException(
                        path + " line " + n + ": " + e.getMessage(), e);
            }
        }
        if (!formatSeen || R == null || gate == null || sigma0 == null)
            throw new IllegalArgumentException(path + " lacks one of the "
                    + "format, R, gate or sigma0 records");
        return new Scenario(poses, scans, R, gate, sigma0);
    }

    private static void need(String[] f, int size) {
        if (f.length != size)
            throw new IllegalArgumentException("'" + f[0] + "' needs " + size
                    + " fields, got " + f.length);
    }

    /**
     * Field {@code i} of a record that must have {@code size} fields, as a
     * finite double.
     */
    private static double num(String[] f, int i, int size) {
        need(f, size);
        double x = Double.parseDouble(f[i]);
        if (!Double.isFinite(x))
            throw new IllegalArgumentException(
                    "not a finite number: " + f[i]);
        return x;
    }

    static void writeMap(Path path, LandmarkMap map) throws IOException {
        // Double.toString prints the shortest decimal that reads back to the
        // same double.
        try (BufferedWriter bw =
                     Files.newBufferedWriter(path, StandardCharsets.UTF_8);
             PrintWriter out = new PrintWriter(bw)) {
            out.print("format,lmlib-map,1\n");
            out.print("scans," + map.associations().size() + "\n");
            for (int i = 0; i < map.landmarks().size(); i++) {
                Landmark lm = map.landmarks().get(i);
                Mat2 s = lm.sigma();
                out.print(String.join(",", "landmark", Integer.toString(i),
                        Double.toString(lm.mu().a()),
                        Double.toString(lm.mu().b()),
                        Double.toString(s.a()), Double.toString(s.b()),
                        Double.toString(s.c()), Double.toString(s.d()),
                        Integer.toString(lm.count())) + "\n");
            }
            for (int k = 0; k < map.associations().size(); k++) {
                List<Integer> chosen = map.associations().get(k);
                for (int j = 0; j < chosen.size(); j++)
                    out.print("assoc," + k + "," + j + "," + chosen.get(j)
                              + "\n");
            }
            if (out.checkError())
                throw new UncheckedIOException(
                        new IOException("cannot write " + path));
        }
    }

    public static void main(String[] args) {
        if (args.length != 2) {
            System.err.println(
                    "usage: java LandmarkMapper scenario.csv map.csv");
            System.exit(2);
        }
        try {
            LandmarkMap map = mapLandmarks(readScenario(Path.of(args[0])));
            writeMap(Path.of(args[1]), map);
            System.out.println(map.landmarks().size() + " landmarks");
        } catch (IOException | RuntimeException e) {
            System.err.println("LandmarkMapper: " + e.getMessage());
            System.exit(1);
        }
    }
}
