# The error each bad scenario file must give: `pmlsm run FILE` exits 2 with one line that
# names the file and matches this regular expression (tests/unit/test_validation.py).
axes_bool.yaml: 'axes = True: expected an integer in \[2, 1000\]'
axes_fraction.yaml: 'axes = 2\.5: expected an integer in \[2, 1000\]'
billion_laughs.yaml: 'too many values once aliases are expanded'
binary.yaml: 'not UTF-8 text \(byte 0 is 0x89\)'
current_loop_rate_not_a_multiple.yaml: 'current_loop\.rate_hz = 15500\.0: must be a whole multiple of the position rate'
deep.yaml: 'nested too deeply \(201 levels; at most 32\)'
description_list.yaml: 'description = \[1, 2\]: expected a string'
duplicate_key.yaml: "duplicate key 'duration_s' at line 3 \\(first at line 2\\)"
duplicate_nested_key.yaml: "duplicate key 'damping' at line 2"
empty.yaml: 'holds no YAML document'
encoder_zero.yaml: 'encoder\.resolution_m = 0 is outside the allowed range \[1e-10, 0\.01\] m'
fuzzy_gains_crossed.yaml: 'fuzzy\.gain_min = 3\.0, gain_max = 1\.0: need 0 <= gain_min <= gain_max'
fuzzy_relative_to_unknown.yaml: "fuzzy\\.relative_to = 'median'; allowed: nominal, mean"
identification_list.yaml: 'identification: expected a mapping of fields, got \[1, 2\]'
identification_sample_time.yaml: "identification\\.sample_time_s: set by the scenario's sample_time_s"
identification_string.yaml: "identification: expected a mapping of fields, got 'abc'"
load_unknown_axis.yaml: 'loads\.axis9: unknown axis; allowed: all, axis1, axis2, axis3'
mass_bounds_crossed.yaml: 'identification\.mass_bounds_kg = \[5, 1\]: expected low < high'
mass_change_negative_after_the_run.yaml: 'loads\.axis2\[0\]\.mass_kg = -7 is outside the allowed range \[0\.05, 1000\] kg'
motor_mass_zero.yaml: 'motors\[0\]\.mass_kg = 0 is outside the allowed range \[0\.05, 1000\] kg'
motors_more_than_axes.yaml: 'motors: expected a list of at most 3 mappings'
name_missing.yaml: 'name: a non-empty string is required'
name_with_slash.yaml: "name = '\\.\\./\\.\\./etc': at most 200 printable characters"
not_a_mapping.yaml: 'expected a mapping at the top level, got list'
not_yaml.yaml: 'not valid YAML: while parsing a flow sequence'
nul_byte.yaml: 'not a text file \(it holds NUL bytes\)'
p2p_move_too_long.yaml: 'reference\.move_time_s = 0\.2 is longer than half a period \(0\.05 s\)'
random_variance_huge.yaml: 'loads\.all\[0\]\.variance_N2 = 1000000000000\.0 is outside the allowed range \[0, 1e\+08\] N\^2'
random_variance_negative.yaml: 'loads\.all\[0\]\.variance_N2 = -2 is outside the allowed range \[0, 1e\+08\] N\^2'
reference_field_of_other_kind.yaml: "reference\\.time_s: unknown field for kind 'square'; allowed: kind, amplitude_m, frequency_hz"
seed_negative.yaml: 'seed = -1 is outside the allowed range \[0, 4294967295\]'
smc_huge.yaml: 'smc\.natural_frequency_radps = 1e\+299 is outside the allowed range \[0\.1, 10000\] rad/s'
smc_inf.yaml: 'smc\.damping = inf: expected a finite number in \[0\.1, 10\]'
smc_nan.yaml: 'smc\.natural_frequency_radps = nan: expected a finite number'
smc_negative.yaml: 'smc\.natural_frequency_radps = -130 is outside the allowed range \[0\.1, 10000\] rad/s'
soft_limits_crossed.yaml: 'soft_limits: min_m = 0\.5 must be below max_m = -0\.5'
spring_huge.yaml: 'loads\.all\[0\]\.stiffness_Npm = 1e\+299 is outside the allowed range \[0, 1e\+07\] N/m'
ss_window_negative.yaml: 'metrics\.ss_window_s = -1 is outside the allowed range \(0, 3600\] s'
step_force_huge.yaml: 'loads\.all\[0\]\.force_N = 1000000\.0 is outside the allowed range \[-100000, 100000\] N'
step_missing_time.yaml: 'loads\.all\[0\]: required field\(s\) missing: time_s'
strategy_unknown.yaml: "strategy = 'fuzzy'; allowed: parallel, master-slave, acc, vgacc"
timeouts_not_nested.yaml: 'supervision: the lockstep time-outs must nest'
unknown_section_field.yaml: 'smc\.gain: unknown field; allowed: natural_frequency_radps'
unknown_top_field.yaml: 'colour: unknown field; allowed: name, description'
watchdog_fraction.yaml: 'supervision\.watchdog_samples = 5\.5: expected an integer in \[1, 100000\] samples'
alias_cycle.yaml: 'an alias at line 2 refers to a value that contains it \(a cycle\)'
yaml11_sexagesimal.yaml: "axes = '1:30': expected an integer in \\[2, 1000\\]"
yaml11_on.yaml: "observer\\.enabled = 'on': expected true or false"
key_with_newline.yaml: "evil\\\\nkey: unknown field"
run_too_large.yaml: 'duration_s = 86400 s at sample_time_s = 0\.001 s with 100 axes: .* GiB of trace; at most 4 GiB'
motors_false.yaml: 'motors: expected a list of at most 3 mappings, got False'
soft_limits_outside_drive.yaml: "soft_limits: \\[-0\\.6, 0\\.5\\] m must lie within the drives' position limits drive_limits: \\[-0\\.6, 0\\.6\\] m by at least 0\\.099 m: the drives look ahead"
drive_limits_crossed.yaml: 'drive_limits: position_min_m = 0\.2 must be below position_max_m = 0\.1'
soft_limits_exclude_start.yaml: "soft_limits: \\[0\\.1, 0\\.45\\] m must contain the movers' start position 0 m"
