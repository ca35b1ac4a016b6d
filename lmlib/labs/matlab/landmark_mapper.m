function landmark_mapper(scenario_file, map_file)
%LANDMARK_MAPPER The lesson's landmark mapper with known poses.
%   For MATLAB and GNU Octave.
%
%   LANDMARK_MAPPER(SCENARIO_FILE, MAP_FILE) reads a scenario file of
%   lmlib.scenario, maps its landmarks and writes the map file in the same
%   format.
%
%   For each scan in order and each measurement of the scan in order: find
%   the landmark nearest in Mahalanobis distance; if its d^2 is within the
%   gate, update it with the EKF (Joseph-form covariance), otherwise start a
%   new landmark at g(x, z) with covariance sigma0^2 I.
%
%   From a shell, in the folder of this file:
%     octave-cli --eval "landmark_mapper('scenario.csv', 'map.csv')"
%     matlab -batch "landmark_mapper('scenario.csv', 'map.csv')"
%
%   Landmarks are stored column-wise: mu is 2-by-N, Sigma is 2-by-2-by-N.
%   Indices in the files are 0-based, as in lmlib; they are 1-based inside.

sc = read_scenario(scenario_file);
map = map_landmarks(sc);
write_map(map_file, map, size(sc.poses, 2));
fprintf('%d landmarks\n', size(map.mu, 2));
end

function map = map_landmarks(sc)
% The lesson's greedy loop over measurements, scan by scan.
M = numel(sc.scan);
map.mu = zeros(2, 0);
map.Sigma = zeros(2, 2, 0);
map.count = zeros(1, 0);
map.assoc = zeros(1, M);            % landmark of each measurement (1-based)
for j = 1:M
    x = sc.poses(:, sc.scan(j));
    z = sc.z(:, j);
    best = 0;
    best_d2 = Inf;
    for i = 1:size(map.mu, 2)
        [y, H, S, d2] = innovate(map.mu(:, i), map.Sigma(:, :, i), x, z, ...
                                 sc.R);
        if d2 < best_d2             % strict: a tie keeps the lower index
            best = i;
            best_d2 = d2;
            best_y = y; best_H = H; best_S = S;
        end
    end
    if best > 0 && best_d2 <= sc.gate
        [map.mu(:, best), map.Sigma(:, :, best)] = ...
            ekf_update(map.mu(:, best), map.Sigma(:, :, best), ...
                       best_y, best_H, best_S, sc.R);
        map.count(best) = map.count(best) + 1;
    else
        best = size(map.mu, 2) + 1;
        heading = x(3) + z(2);
        map.mu(:, best) = x(1:2) + z(1) * [cos(heading); sin(heading)];
        map.Sigma(:, :, best) = sc.sigma0^2 * eye(2);
        map.count(best) = 1;
    end
    map.assoc(j) = best;
end
map.scan = sc.scan;
end

function [y, H, S, d2] = innovate(mu, Sigma, x, z, R)
% Innovation y = z - h(x, mu), its Jacobian H = dh/dm,
% S = H Sigma H' + R and d^2.
d = mu - x(1:2);
q = d' * d;
if q == 0                           % a mean on the sensor is unobservable
    y = [0; 0]; H = zeros(2); S = R; d2 = Inf;
    return
end
r = sqrt(q);
y = [z(1) - r; wrap_angle(z(2) - atan2(d(2), d(1)) + x(3))];
H = [ d(1) / r, d(2) / r;
     -d(2) / q, d(1) / q];
S = H * Sigma * H' + R;
S = (S + S') / 2;
d2 = y' * (S \ y);
end

function [mu, Sigma] = ekf_update(mu, Sigma, y, H, S, R)
% EKF update with the Joseph-form covariance, symmetrised.
K = (Sigma * H') / S;
IKH = eye(2) - K * H;
mu = mu + K * y;
Sigma = IKH * Sigma * IKH' + K * R * K';
Sigma = (Sigma + Sigma') / 2;
end

function a = wrap_angle(a)
% Wrap into [-pi, pi).
a = mod(a + pi, 2 * pi) - pi;
a(a >= pi) = a(a >= pi) - 2 * pi;
end

function sc = read_scenario(file)
text = fileread(file);
lines = regexp(text, '\r?\n', 'split');
poses = zeros(3, numel(lines));
z = zeros(2, numel(lines));
scan = zeros(1, numel(lines));
K = 0; M = 0;
sc = struct('R', [], 'gate', [], 'sigma0', []);
format_seen = false;
for n = 1:numel(lines)
    line = strtrim(lines{n});
    if isempty(line) || line(1) == '#'
        continue
    end
    if ~format_seen
        if ~strcmp(line, 'format,lmlib-scenario,1')
            error('landmark_mapper:format', ...
                  '%s line %d: expected format,lmlib-scenario,1', file, n);
        end
        format_seen = true;
        continue
    end
    f = strsplit(line, ',');
    v = str2double(f(2:end));
    if any(~isfinite(v))
        error('landmark_mapper:number', ...
              '%s line %d: not a finite number in "%s"', file, n, line);
    end
    switch f{1}
        case 'R'
            need(4);
            sc.R = [v(1), v(2); v(3), v(4)];
        case 'gate'
            need(1);
            sc.gate = v(1);
        case 'sigma0'
            need(1);
            sc.sigma0 = v(1);
        case 'pose'
            need(4);
            if v(1) ~= K
                error('landmark_mapper:order', ...
                      '%s line %d: poses out of order', file, n);
            end
            K = K + 1;
            poses(:, K) = v(2:4)';
        case 'z'
            need(4);
            if v(1) < 0 || v(1) >= K
                error('landmark_mapper:order', ...
                      '%s line %d: z before its pose', file, n);
            end
            M = M + 1;
            scan(M) = v(1) + 1;
            z(:, M) = v(2:3)';
        otherwise
            error('landmark_mapper:record', ...
                  '%s line %d: unknown record "%s"', file, n, f{1});
    end
end
if ~format_seen || isempty(sc.R) || isempty(sc.gate) || isempty(sc.sigma0)
    error('landmark_mapper:incomplete', ...
          ['%s lacks one of the format, R, gate ', ...
           'or sigma0 records'], file);
end
% Measurements are processed scan by scan; sort is stable, so the order
% within a scan is kept.
[scan, order] = sort(scan(1:M));
sc.scan = scan;
sc.z = z(:, order);
sc.poses = poses(:, 1:K);

    function need(count)
        if numel(v) ~= count
            error('landmark_mapper:fields', ...
                  '%s line %d: "%s" needs %d fields', file, n, f{1}, ...
                  count + 1);
        end
    end
end

function write_map(file, map, n_scans)
fid = fopen(file, 'w');
if fid < 0
    error('landmark_mapper:write', 'cannot write %s', file);
end
cleaner = onCleanup(@() fclose(fid));
fprintf(fid, 'format,lmlib-map,1\nscans,%d\n', n_scans);
for i = 1:size(map.mu, 2)
    S = map.Sigma(:, :, i);
    % %.17g: 17 significant digits read back to the same double
    fprintf(fid, 'landmark,%d,%.17g,%.17g,%.17g,%.17g,%.17g,%.17g,%d\n', ...
            i - 1, map.mu(:, i), S(1, 1), S(1, 2), S(2, 1), S(2, 2), ...
            map.count(i));
end
j = 0;
for m = 1:numel(map.assoc)
    if m > 1 && map.scan(m) ~= map.scan(m - 1)
        j = 0;                      % a new scan: positions restart at 0
    end
    fprintf(fid, 'assoc,%d,%d,%d\n', map.scan(m) - 1, j, map.assoc(m) - 1);
    j = j + 1;
end
end
