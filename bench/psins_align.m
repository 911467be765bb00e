function psins_align(psins_dir, manifest, settings)
% PSINS_ALIGN  Octave driver of bench/psins_compare.py: PSINS coarse + fine alignment of exported runs.
%
%   psins_align(psins_dir, manifest, settings)
%
% psins_dir: a PSINS toolbox checkout (it and its base/ tree are put on the path for this session only; PSINS's
%   psinsinit is not run, so nothing is saved to the Octave path).
% manifest: a text file, one run per line: "<input.bin> <output.txt>". The input holds float64 rows
%   [wm_x wm_y wm_z vm_x vm_y vm_z t] (rad, m/s, s), row-major, in PSINS's imu layout: angle and velocity
%   increments of the IMU frame over (t_prev, t].
% settings: struct with fields
%   pos        [lat; lon; h] (rad, rad, m)
%   wie        Earth rate (rad/s), handed to PSINS's glvf
%   g          gravity magnitude at pos (m/s^2): glv.g0 is scaled so that PSINS's earth(pos) gives it
%              (NaN: PSINS's own normal gravity)
%   coarse_s   aligni0 takes the increments with t <= coarse_s, alignvn all later ones
%   imuerr     [eb_dph db_ug web_dpsh wdb_ugpsHz] for imuerrset
%   wvn        alignvn velocity measurement noise (m/s)
%   phi0_arcsec  alignvn initial misalignment 1-sigma [E N U] (arcsec)
%
% Each output file gets "key value..." lines: t_coarse (s, end of aligni0), att_coarse (rad, PSINS
% [pitch roll yaw]), t_end (s, the last alignvn step), att (rad), Cnb (row-major, the IMU frame to ENU),
% wall_coarse_s, wall_fine_s, gravity_mps2 (what PSINS's earth(pos) returned).
%
% PSINS functions used, unmodified: glvf, earth, imuerrset, aligni0(imu, pos, 0) and
% alignvn(imu, att0, pos, phi0, imuerr, wvn, 0).
    addpath(psins_dir);  % psinsenvi.m, which glvf calls
    addpath(genpath(fullfile(psins_dir, 'base')));
    global glv
    glv = glvf([], [], settings.wie);
    glv.isfig = 0;
    pos = settings.pos(:);
    if isfinite(settings.g)
        eth = earth(pos);
        glv.g0 = glv.g0 * settings.g / eth.g;
    end
    eth = earth(pos);
    timebar(0, 0);  % no wait bars (there is no display)
    e = settings.imuerr;
    imuerr = imuerrset(e(1), e(2), e(3), e(4));
    phi0 = settings.phi0_arcsec(:) * glv.sec;
    fid = fopen(manifest, 'r');
    if fid < 0, error('psins_align: cannot open %s', manifest); end
    lines = {};
    while true
        s = fgetl(fid);
        if ~ischar(s), break; end
        s = strtrim(s);
        if ~isempty(s), lines{end+1} = s; end  %#ok<AGROW>
    end
    fclose(fid);
    for k = 1:numel(lines)
        parts = strsplit(lines{k}, ' ');
        imu = read_imu(parts{1});
        coarse = imu(:, end) <= settings.coarse_s + 1e-9;
        t0 = tic;
        att_c = aligni0(imu(coarse, :), pos, 0);
        wall_c = toc(t0);
        t_c = imu(find(coarse, 1, 'last'), end);
        t0 = tic;
        [att, attk] = alignvn(imu(~coarse, :), att_c, pos, phi0, imuerr, settings.wvn, 0);
        wall_f = toc(t0);
        Cnb = a2mat(att);
        out = fopen(parts{2}, 'w');
        fprintf(out, 't_coarse %.17g\n', t_c);
        fprintf(out, 'att_coarse %.17g %.17g %.17g\n', att_c);
        fprintf(out, 't_end %.17g\n', attk(end, end));
        fprintf(out, 'att %.17g %.17g %.17g\n', att);
        fprintf(out, 'Cnb'); fprintf(out, ' %.17g', Cnb'); fprintf(out, '\n');
        fprintf(out, 'wall_coarse_s %.6f\nwall_fine_s %.6f\n', wall_c, wall_f);
        fprintf(out, 'gravity_mps2 %.17g\n', eth.g);
        fclose(out);
    end
end

function imu = read_imu(path)
    fid = fopen(path, 'r', 'ieee-le');
    if fid < 0, error('psins_align: cannot open %s', path); end
    imu = fread(fid, [7, Inf], 'double')';
    fclose(fid);
end
