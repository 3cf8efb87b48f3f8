# PoseIDON workflow configuration. Defaults are the paper's parameters.
# A survey file of your own may hold only what differs, e.g.
#   dives: [/data/dive07, /data/dive08]
# and is merged over this one with `snakemake --configfile my_survey.yaml`.

# Dive folders to process (dive.yaml + objects.csv + one folder per object; see README).
# The default is the bundled synthetic sample dive.
dives:
  - resources/sample_dive

# Folder that receives every output: results/<dive>/<object>/... and results/summary.csv.
results_dir: results

# Folder of the template sets (one per CAD model and template settings, named by a hash of the
# mesh bytes and the settings). Rendering them is the slowest start of a first run; point this
# at one folder to share them between dives, surveys and results folders (null:
# <results_dir>/templates). Two runs must not build the same set at the same time.
templates_dir: null

# Registry of CAD models (meters); objects.csv's cad_model names one of its entries.
cad_registry: resources/cad/models.yaml

# --- frames: sample the clip, drop blurred frames (paper 3.2) ---
frames:
  # A frame is skipped as blurred when its variance of the Laplacian is below this
  # fraction of the clip's median.
  blur_ratio: 0.25
  # JPEG quality of frames sampled from a video.
  jpeg_quality: 95
  # At most this many sharp frames go on to sfm, evenly spaced over the clip (first and last
  # kept; null: all). Bounds the time and memory of every later stage on long clips; raise
  # frame_step_s in dive.yaml instead where a video is sampled too densely.
  max_frames: 300

# --- preprocess: crop and Telea inpainting of the burned-in overlay (paper 3.5) ---
preprocess:
  # Find the overlay yourself when dive.yaml names no overlay_mask.
  detect_overlay: true
  # Inpainting radius in pixels (OpenCV's INPAINT_TELEA).
  inpaint_radius: 3
  # The overlay mask is grown by this many pixels before inpainting.
  mask_dilate_px: 2

# --- sfm: COLMAP structure-from-motion (paper 3.7) ---
sfm:
  # Camera model when dive.yaml gives no `camera` (COLMAP's names): RADIAL (one focal length,
  # radial distortion k1 and k2), SIMPLE_RADIAL (k1 only), OPENCV (fx, fy, k1, k2, p1, p2),
  # FULL_OPENCV, OPENCV_FISHEYE, or the distortion-free SIMPLE_PINHOLE and PINHOLE. ROV
  # cameras behind flat or dome ports distort; a known camera is held fixed.
  camera_model: RADIAL
  # Refine the principal point (cx, cy) in a final bundle adjustment ...
  refine_principal_point: true
  # ... when at least this many frames are registered (short clips do not constrain it). A
  # circling survey at a steady pitch barely constrains its vertical position, which trades
  # with the focal length: where it is known, give it in dive.yaml (camera: {principal_point})
  # and it is held.
  principal_point_min_frames: 20
  # First guess of the focal length, as a multiple of the larger image side. ROV cameras are
  # wide-angle (HFOV 80-110 degrees: 0.35-0.6 x the width), far from COLMAP's 1.2 for photos.
  focal_length_factor: 0.7
  # Where mapping from that guess registers fewer than retry_below of the frames, it starts
  # again from each of these guesses, and the model with the most frames is kept (a
  # wide-angle lens with strong distortion can lose the mapper when the guess is far off).
  retry_focal_factors: [0.5, 0.8, 1.6]
  retry_below: 0.8
  # COLMAP mapper thresholds: inlier matches of the first pair, and inliers (count and share of
  # the frame's 2D-3D matches) to register a frame; COLMAP's defaults. Where mapping under them
  # registers fewer than retry_below of the frames, it runs again (each focal guess again)
  # under relaxed_mapper: turbid water and marine snow leave neighbouring frames 20-80
  # verified matches instead of hundreds, and 30 inliers then stopped the model at its first
  # pair on 3 of 10 hard synthetic clips (seeds 10-14); 15 registered 30 of 30 frames on two
  # of them (focal error 0.5 % and 3.2 %), 3 of 30 on the third.
  mapper:
    init_min_num_inliers: 100
    abs_pose_min_num_inliers: 30
    abs_pose_min_inlier_ratio: 0.25
  relaxed_mapper:
    init_min_num_inliers: 50
    abs_pose_min_num_inliers: 15
    abs_pose_min_inlier_ratio: 0.15
  # A model with fewer of the clip's frames than this fails the object's sfm, with the count
  # in its status (the object's row says why), instead of passing a fragment on.
  min_registered_fraction: 0.5
  # SIFT features kept per frame (more: slower matching, sometimes more frames registered).
  max_num_features: 4096
  # SIFT detection threshold; below COLMAP's 0.0067 for dark, flat deep-sea footage.
  peak_threshold: 0.004
  # CLAHE clip limit of the grey copies that features are found on (0: no equalisation).
  clahe_clip: 2.0
  # Pairs to match: retrieval (each frame with its next `overlap` frames and with the
  # `loop_pairs` frames outside that window that look most alike: a bag of visual words
  # clustered from the clip's own SIFT, `vocabulary_words` words), sequential (the next
  # `overlap` frames only) or exhaustive (every pair). Retrieval's pairs grow as the frames,
  # exhaustive's as their square; the loop partners tie the frames where the ROV comes back
  # past the object, which pins the focal length. On the 40-frame 1280x720 benchmark clip:
  # 495 pairs instead of 780, sfm 174 s instead of 212, focal error -0.22 % (-0.25 % with
  # every pair).
  matching: retrieval
  loop_pairs: 5
  vocabulary_words: 1024
  # Neighbours in time: each frame is matched with the next `overlap` frames, or (sequential
  # only) with quadratic_overlap with those 1, 2, 4, ... 2^(overlap-1) frames ahead instead
  # (COLMAP 3.12+ does one or the other, not both).
  overlap: 10
  quadratic_overlap: false
  # Matches a pair needs after geometric verification to count.
  min_num_inliers: 15
  # Random seed of RANSAC and the mapper.
  seed: 0
  # Match and map on one thread so that two runs give the same model (SIFT extraction keeps
  # its threads). COLMAP's threaded CPU matcher now and then returns other matches for a
  # pair, and the burial depth of the integration clip moved by up to 19 mm between runs;
  # false: faster sfm on many cores, runs that differ.
  deterministic: true
  # Bundle adjustments (the mapper's and the final one) stop once an iteration changes the
  # cost by less than this fraction (COLMAP's default 0 runs to its iteration cap), and the
  # mapper's global adjustments leave out the 3D points that add no coverage of the frames
  # (COLMAP's ignore_redundant_points3D). On the 1280x720 benchmark clip, mapping 80 frames
  # took 196 s of CPU with neither and 84 s with both (40 frames: 46 -> 28 s with the points
  # left out), and the focal error went from +0.015 % to +0.020 % (40: -0.22 % both).
  ba_function_tolerance: 1.0e-6
  ba_skip_redundant_points: true
  # Loss of the final adjustment (COLMAP's: trivial, soft_l1, cauchy, huber...) and its scale
  # (px). Features that move with the camera (highlights and lamp shadows on the object: about
  # 1 px^2 against 0.3 on the floor) drag f, the principal point and the poses together under
  # squared residuals. On 12 normal-difficulty clips (eval_workflow, seeds 0 3 4 5 6 8): mean
  # focal error 0.73 % -> 0.40 %, within 1 % on 8 -> 12; trivial gives the old adjustment.
  final_loss: cauchy
  final_loss_scale_px: 0.5
  # Where SIFT extraction and matching run: auto (the GPU where pycolmap has CUDA, i.e.
  # `bash run.sh --gpu`, and the machine has a CUDA device; else the CPU), cpu or cuda.
  device: auto

# --- undistort: the lens taken out of the frames, once, after sfm ---
# Every later stage reads the undistorted frames and the pinhole K of cameras.json.
undistort:
  # A lens that moves no pixel by more than this (px) keeps its frames as they are (linked,
  # not resampled).
  max_shift_px: 0.25

# --- dense: dense point cloud (paper 3.7) ---
dense:
  # auto (PatchMatch where pycolmap has CUDA, else cpu), patchmatch or cpu.
  backend: auto
  # CPU multi-view stereo: semi-global matching of rectified neighbour pairs, fused across views.
  cpu:
    # Frames larger than this (longest side, pixels) are matched downscaled. 960 px and 2
    # partners per view (were 1280 and 4): dense 54 s -> 12 s on 40 frames of 1280x720, the
    # normal evaluation's burial, pose and cloud figures unchanged within noise. 832 (was
    # 960): dense 5.9 s -> 4.5 s on the bench object (semi-global matching costs pixels times
    # disparities, the cube of this); normal seeds 0-9 mean burial error 1.35 -> 0.98 cm,
    # AR_MSSD 0.90 -> 0.94 (the geometric masks and every later stage change with the cloud).
    max_image_size: 832
    # Stereo partners: median triangulation angle over the shared sparse points, target and range.
    pair_angle_deg: 10.0
    min_angle_deg: 2.0
    max_angle_deg: 20.0
    # Partners per view (each gives a depth map; a pixel keeps the mean of the estimates near
    # their median where those are at least half of them).
    pairs_per_view: 2
    # Matching window (pixels, odd). Large windows suit the weakly textured, shiny surfaces of
    # munitions and barrels; small ones keep thin parts.
    block_size: 9
    # Views each depth is checked against, and how many must agree (relative depth_tol).
    consistency_views: 8
    min_consistent: 2
    depth_tol: 0.01
    # Block matching bleeds a near surface's depth onto the background beside its outline (by
    # about half the window): edge_trim_px > 0 drops the pixels within that many of a surface
    # farther by more than edge_jump (relative) from each view's depth map. With the ROV's
    # lights beside the camera every object casts a dark, textureless shadow behind it, which
    # block matching fills with the object's depth in every view alike (so fusion keeps it):
    # on a slender object the geometric masks, the object cloud and the size correction all
    # took that halo for object (4 % of an upright mousetrap's points 6 cm or more off its
    # surface; 0.5 % trimmed by 6 px). At 6 px (832 px frames), normal seeds 10-19: mean
    # burial error 2.57 -> 1.93 cm, largest 22.6 -> 10.8 cm, mask Dice of the mousetraps
    # 0.46-0.78 -> 0.46-0.87; seeds 0-9: 0.98 -> 0.87 cm, largest 4.5 -> 2.5 cm.
    edge_trim_px: 6
    edge_jump: 0.05
    # A point from every pixel_step-th row and column of the view that first sees a surface.
    pixel_step: 2
  # COLMAP PatchMatch stereo and fusion (GPU builds of pycolmap only).
  patchmatch:
    # Frames larger than this (longest side, pixels) are matched downscaled.
    max_image_size: 1280
    # PatchMatch iterations and window radius (pixels).
    num_iterations: 5
    window_radius: 5

# --- segment_cloud: object and floor points from the masks (paper 3.7) ---
segment_cloud:
  # A point is object where it lands in at least this fraction of the masks that see it
  # (the paper: half).
  min_ratio: 0.5
  # Masked frames that must see a point for it to be object.
  min_views: 1
  # A frame sees a point only when nothing in the cloud is nearer on its pixel by more than
  # this fraction of the depth (null: every frame it projects into, the paper's bare rule).
  occlusion_tol: 0.03
  # Resolution of that visibility test, as a fraction of the image size.
  zbuffer_scale: 0.25
  # Statistical outlier removal of the object points: neighbours, and standard deviations
  # above the mean neighbour distance (null: keep all). Removed points go to the floor.
  outlier_neighbors: 20
  outlier_std_ratio: 2.0

# --- segment: object masks (paper 3.6) ---
segment:
  # Backend for every object unless an override below says otherwise:
  #   grounded_sam  the paper's Grounding DINO box + SAM mask (needs the models' weights,
  #                 fetched once with `poseidon fetch-models` on a machine with internet);
  #   geometric     offline, no weights: what stands proud of the floor in the dense cloud,
  #                 projected into each frame (runs after the sfm and dense stages);
  #   provided      the dive's own masks/ (from a labelling tool), one per frame stem.
  backend: geometric
  # Replace every mask by its convex hull (the paper: SAM leaves holes and bays).
  hull: true
  # Settings for one dive (key: its name in dive.yaml) or one object (key: <dive>/<object>),
  # merged over the ones here, e.g.
  #   overrides:
  #     sanpedro-2023-d07: {backend: grounded_sam}
  #     sanpedro-2023-d07/barrel_03: {backend: provided}
  overrides: {}
  grounded_sam:
    # Hugging Face model ids or local folders. SAM 2 ids (e.g. facebook/sam2.1-hiera-tiny)
    # work too where torchvision is installed.
    models:
      grounding_dino: IDEA-Research/grounding-dino-tiny
      sam: facebook/sam-vit-base
    # Folder of fetched models (<models_dir>/<model id>); runs never download.
    models_dir: models
    # Text prompt; null takes the CAD model's prompt in models.yaml
    # (the paper's "seabed underwater junk").
    prompt: null
    # Grounding DINO score a box needs; only the highest-scoring box is used.
    box_threshold: 0.35
    # Score a word of the prompt needs to label a box.
    text_threshold: 0.25
    # auto (the GPU if torch sees one), cpu, cuda, cuda:1, ...
    device: auto
    # Frames per forward pass.
    batch_size: 4
  geometric:
    # Lengths are fractions of the camera-to-scene distance (the cloud has no scale).
    # RANSAC inlier distance of the floor plane.
    plane_threshold: 0.01
    # The floor is fitted to points within this distance of where the cameras look.
    floor_radius: 0.6
    # Points this far above the floor stand proud of it...
    min_height: 0.015
    # ...or this many times the floor's scatter, where the cloud is noisier (murky water).
    noise_factor: 3.0
    # Proud points closer than this are one connected part.
    link: 0.02
    # The object is the part with most points within this distance of the view's centre.
    search_radius: 0.3
    # Object points with fewer neighbours (within density_radius) than min_density times
    # the median are dropped: stray points at the object's edges would widen its hull.
    density_radius: 0.01
    min_density: 0.25
    # A part whose lowest points (1st percentile) stand higher than this fraction of its
    # height, and more than three proud heights up, floats (stereo found only its top: an
    # upright drum's lit lid above sides too dark to match); the masks then cover the column
    # from it down to the floor. Normal seed 20's upright drum: its part's lowest points at
    # 0.71 of its height, masked by its lid alone (Dice 0.73 -> 0.93, scale error +14 ->
    # +9 %, burial error 12.0 -> 6.4 cm). The 87 other objects of the evaluation sets: at
    # most 0.19 where the lowest points stand more than three proud heights up, up to 0.65
    # on thin lying mousetraps whose lowest points are at the proud height. 0 never extends.
    float_fraction: 0.5

# --- templates and coarse_pose: monocular FoundPose hypotheses (paper 3.8) ---
# Templates are made once per CAD model in results/templates/<model>/<key>/, shared by every
# object and dive that uses the model; <key> hashes these settings and the mesh, so changing
# one makes a new set and nothing else does.
templates:
  # Patch features of templates and frames:
  #   dinov2      the paper's (FoundPose): DINOv2 through transformers; needs the weights,
  #               fetched once with `poseidon fetch-models` on a machine with internet;
  #   silhouette  offline, no weights: mask-shape and edge-direction descriptors. Made for
  #               synthetic dives and machines without the weights; see the README before
  #               trusting it on real footage.
  backend: silhouette
  dinov2:
    # Hugging Face model id or local folder (FoundPose: ViT-S/14 with registers).
    models:
      dinov2: facebook/dinov2-with-registers-small
    # Folder of fetched models (<models_dir>/<model id>); runs never download.
    models_dir: models
    # Transformer block whose tokens are the patch descriptors (0-based; FoundPose: 9).
    layer: 9
    # auto (the GPU if torch sees one), cpu, cuda, cuda:1, ...
    device: auto
    # Crops per forward pass.
    batch_size: 8
  silhouette:
    # Directions in which each patch measures its distance to the mask's edge (even).
    n_rays: 16
    # Orientation bins of the edge-direction histograms.
    n_bins: 8
    # Weights of edge distances, place in the crop and edge directions in a descriptor.
    w_rays: 1.0
    w_position: 0.5
    w_edges: 0.3
    # Edges this close (crop pixels) to the mask's outline are left to the rays.
    edge_margin_px: 4
  # Camera directions on the viewsphere (FoundPose: 57) and rotations about the optical axis
  # per direction (FoundPose: 14).
  n_viewpoints: 57
  n_inplane: 14
  # Side in pixels of the square crops of templates and frames (a multiple of 14).
  crop_size: 420
  # Margin around the object's box on each side, as a fraction of its larger side.
  crop_rel_pad: 0.2
  # Distance of the template cameras in object diameters (sets their perspective).
  distance_diameters: 2.5
  # PCA dimensions of the patch descriptors (FoundPose: 256).
  pca_components: 256
  # Visual words of the k-means vocabulary (FoundPose: 2048).
  n_words: 2048
  # Nearest words each descriptor votes for in its tf-idf bag (FoundPose: 3).
  tfidf_k: 3
  # Seed of the PCA and k-means subsampling.
  seed: 0

coarse_pose:
  # Pose hypotheses per frame: templates retrieved by tf-idf similarity (paper: H = 5).
  n_hypotheses: 5
  # Best cyclic nearest-neighbour matches kept per template (FoundPose: 300).
  top_k_matches: 300
  # EPnP-RANSAC iterations and inlier threshold in crop pixels (FoundPose: 400, 10 px).
  ransac_iterations: 400
  ransac_threshold_px: 10.0
  # Polish each pose on its RANSAC inliers (Levenberg-Marquardt).
  refine_lm: true
  # Then each pose is fitted to the mask's outline (Gauss-Newton steps; 0: off), with robust
  # weights of this scale in crop pixels; hypotheses are ranked by that fit.
  contour_iterations: 8
  contour_sigma_px: 3.0
  # Outline facing down in the frame, within this angle in degrees, is left out of that
  # fit: it is where the seafloor cuts a partly buried object (0: use the whole outline).
  floor_side_deg: 60.0
  # Masks are eroded by this much (m at the object) first: real objects are fatter than
  # their CAD (encrustation, sediment, the mask's convex hull).
  mask_margin_m: 0.02
  # Frames whose mask has fewer pixels get no hypotheses (listed as missing).
  min_mask_px: 200

# --- scale: metric scale from the monocular poses (paper 3.9.1, Eq. 3) ---
scale:
  # RANSAC inlier threshold: distance of a hypothesis' object centre to the consensus (m).
  threshold_m: 0.15
  # RANSAC iterations (minimal samples are pairs of hypotheses from two cameras).
  iterations: 2000
  # Fewer registered frames with hypotheses than this: no scale, the object gets a status.
  min_frames: 3
  # Random seed of the sampling (results are reproducible).
  seed: 0

# --- refine_pose: ICP and symmetry-aware rotation averaging (paper 3.9.2) ---
refine_pose:
  # Refine every scale inlier by ICP against the object cloud (the paper finds the gain small).
  icp: true
  # ICP drops cloud points farther than mean + icp_t_std standard deviations from the CAD.
  icp_t_std: 2.0
  # Rounds of re-trimming (each runs up to 10 ICP iterations).
  icp_rounds: 10
  # Points sampled on the CAD surface for ICP.
  icp_samples: 4000
  # The object cloud is randomly thinned to at most this many points for ICP.
  icp_max_points: 5000
  # ICP is skipped when the object cloud has fewer points than this.
  min_cloud_points: 50
  # ICP is local: from a wrong start it settles in a wrong fit (a half-buried upright barrel
  # started at 45 degrees fits as one lying down, 36 cm shallower). Every result is scored by
  # one cost, the mean squared distance of all cloud points to the posed CAD, each capped at
  # icp_cost_tau_m (m); only results within 1 + icp_cost_margin of the best are averaged.
  icp_cost_tau_m: 0.05
  icp_cost_margin: 0.5
  # Along a continuous symmetry axis only the object's end faces pin its position: where
  # fewer than icp_axial_min_points cloud points lie within icp_axial_tol_m (m) of them,
  # ICP's motion along the axis is undone (the monocular position is kept).
  icp_axial_min_points: 30
  icp_axial_tol_m: 0.02
  # Starts within icp_group_m (m) and icp_group_deg of an earlier start (after turning both
  # by symmetry towards the monocular average) share its ICP and take its result. ICP's basin
  # is far wider: on a 1280x720 barrel clip 187 starts 2-8 cm apart converged within 1-3 mm,
  # and 0.05 m / 5 deg ran 24 ICPs instead of 187 (refine_pose 32 s -> 6 s) for a pose 0.36 mm
  # away. 0: every start runs its own ICP.
  icp_group_m: 0.05
  icp_group_deg: 5.0
  # The leaders first run icp_probe_rounds rounds on icp_probe_points cloud points; those that
  # then lie within a tenth of icp_group_m / icp_group_deg of each other finish as one, on the
  # whole cloud, for the remaining rounds. On the 1280x720 barrel clip 36 full-cloud ICPs
  # became 7 (refine_pose 9.8 -> 3.2 s) for a final pose 0.38 mm away. 0 (or icp_probe_rounds
  # not below icp_rounds, or a cloud of no more than icp_probe_points): no probe.
  icp_probe_points: 1000
  icp_probe_rounds: 5
  # The averaged rotation follows the votes; where the kept results of another rotation mode
  # (at least icp_mode_min of them) fit the cloud with a best cost below 1 - icp_mode_margin
  # times the averaged mode's best, that mode is averaged instead (a depth charge seen from
  # above: 121 of 124 hypotheses flipped end for end, the 3 right ones 19 % cheaper). On the
  # seven evaluation sets (fcab237) it switched six depth charges: normal s20 1.5 -> 3.0 cm,
  # right way up and no longer flagged; hard s2 14.0 -> 1.3, s5 6.1 -> 5.2, s7 17.6 -> 9.8,
  # s8 48 -> 48 cm; and hard s2's other one 12.5 -> 38.9 cm, into a mode whose silhouette
  # the masks reject (IoU 0.41; flagged before and after; now vetoed, below). The flipped
  # depth charges' other modes cost 0.73-0.85 of the voted one's best; right objects have
  # other modes up to 13 % cheaper (hard s19 mousetrap_02; a smoke float and two mousetraps
  # 4-7 %). 1: never switch.
  icp_mode_margin: 0.15
  icp_mode_min: 2
  # The masks can veto that switch: where the switched average's silhouette IoU (the CAD above
  # the floor plane, against the masks) is below this fraction of the voted average's, the
  # vote stands. Measured as refine_pose computes it (e21e951): hard s2's wrong switch fell to
  # 0.67 of its IoU (0.602 -> 0.406); the other six switches kept 0.92-1.12 (the sample
  # dive's 0.92). 0: the masks never veto.
  icp_mode_iou_ratio: 0.8
  # ICP matches the cloud to the CAD, so CAD surface standing in water the cameras saw empty
  # costs it nothing: a rocket nose down slid up its own length (normal synthetic seed 15,
  # 37 cm off at the true scale) or turned end for end and slid until its slim tube met the
  # cloud's (hard seed 11, 18 cm off, fitting the cloud better than the truth does). ICP is
  # run again from the averaged pose shifted by basin_shifts of the model's length along its
  # long axis both ways, each also turned end for end where that is no symmetry, with the CAD
  # at the object's size in the cloud; each result is scored by ICP's cost plus the same
  # capped cost of the CAD samples above the floor that face a camera to the nearest object or
  # floor point (at most basin_floor_points floor points). Where the best start's score is
  # below 1 - basin_margin times the averaged pose's own, its result is the pose (the
  # hypotheses move with it). Not made where the size correction is refused (the CAD at
  # another size than the object's fits no basin). On the 69 objects of normal 0-24 and hard
  # 5-14 right poses kept at least 0.87 of their own score; the six switched ones had 0.32-0.76.
  # false: no search.
  basin_search: true
  basin_shifts: [0.25, 0.5]
  basin_margin: 0.2
  basin_floor_points: 20000
  # RANSAC inlier threshold of the rotation averaging (rad).
  rotation_threshold_rad: 0.2
  # Weigh each hypothesis' vote in the rotation averaging by its rank in its frame,
  # 1 / (1 + rank), instead of counting all alike (the paper): on an object that looks nearly
  # the same end for end, a frame's lower ranks hold the other end (a smoke float whose best
  # hypotheses had the right end up in 29 of 30 frames was averaged upside down, 84 to 65).
  rank_votes: true
  # Mean thickness (m) of the crust of sediment and marine growth on the objects: ICP and the
  # size correction fit the CAD grown by it to the cloud (the burial measures stay the bare
  # CAD's). The paper blames its underestimated depths on that extra volume. On the normal
  # synthetic dives (crusts of 1-3 cm) the bare CAD showed 1-7 % larger in the cloud than its
  # CAD at the true scale, and the rigid depths were all too shallow; grown by 1.5 cm the
  # ratio there was 1.001 (std 0.014). 0: objects as clean as their CAD.
  coat_m: 0.015
  # Size correction: after ICP that CAD is fitted to the object cloud by a similarity (ratio
  # k: the object's size in the cloud over its CAD's, off 1 by about the scale's error). The
  # final poses are those of the resized CAD with the world divided by k (each camera's
  # distance to the object in meters), and burial reads the depth off it, so a scale k times
  # off no longer puts (1 - k) of the visible height into the depth. Not applied without
  # ICP, or where k is more than size_correction_max from 1; size_samples CAD samples.
  size_correction: true
  size_correction_max: 0.5
  size_samples: 20000
  # Stereo puts weakly textured, curved surfaces behind themselves (the lamp's shading moves
  # with the camera over them as a highlight does), never in front: once fitted, the
  # similarity goes on without the cloud points more than this far inside the resized CAD
  # (m; null: the symmetric fit only). On the normal synthetic dives half of an upright depth
  # charge's cloud lay 2-9 cm inside it and shrank the CAD 7-11 %; a drum's cloud lies within
  # 2 cm of it. The symmetric fit stays where the cut keeps fewer than half of the points or
  # shrinks the CAD, and for models narrower than size_inside_min_diameter_m (Table 1
  # diameter): the bias grows with the surface's radius, and on a thin rocket (0.18 m) it is
  # within the cloud's noise, whose outward part the cut then takes for size (hard seed 4's
  # mousetrap 2.1 -> 6.3 cm; +12 % on a synthetic 9 cm rocket with 2 cm of noise).
  size_inside_m: 0.02
  # The one-sided fit is kept only where at least size_inside_min_tail of the cloud lies more
  # than size_inside_tail_sigmas of its noise (read off the side of its peak that the bias
  # does not reach) inside the CAD: without such a bias the cut takes the inner half of the
  # noise's tail for one and grows the CAD (+10.7 % on hard seed 14's depth charge, 1.3 % of
  # its points beyond 3 sigmas; the normal dives' biased depth charges: 5-13 %). 0: no test.
  size_inside_tail_sigmas: 3.0
  size_inside_min_tail: 0.03
  size_inside_min_diameter_m: 0.3
  # Random seed (CAD sampling, cloud thinning).
  seed: 0

# --- burial: seafloor plane and burial depth (paper 3.10) ---
burial:
  # RANSAC inlier threshold of the seafloor plane (m).
  plane_threshold_m: 0.05
  # RANSAC iterations of the plane fit.
  plane_iterations: 2000
  # Only floor points within this distance of the object centre define its plane (m).
  floor_radius_m: 2.5
  # Fewer floor points than this: status "no floor".
  min_floor_points: 50
  # Fewer registered frames than this: status "too few registered frames".
  min_frames: 3
  # Evidence (burial.json "evidence"): posed CAD and object cloud "see" each other within
  # this distance (m); frames resampled to measure the spread of the inlier hypotheses.
  support_tol_m: 0.02
  bootstrap: 200
  # burial_depth_interval_m is the depth -+ interval_z sigma (1.645: 90 %), sigma from that
  # spread and the predicted error below.
  interval_z: 1.645
  # Confidence (poseidon.aggregate.confidence): the predicted error (m) is the sum of these weights
  # times their terms; an object whose predicted error exceeds threshold_m is flagged
  # low_confidence, and its confidence 1 / (1 + (error / threshold_m)^2) is below 0.5.
  # Fitted by benchmarks/calibrate_confidence.py --hold cad_mostly_unseen on hard seeds 0-4
  # (2 objects each, ICP on, as the workflow runs: 10 objects), each weight shrunk towards its
  # prior, the threshold 0.8 of the lowest predicted error of an object more than 10 cm off;
  # reported on hard seeds 5-9 and 10-14 and normal seeds 0-9 and 10-19, which the fit never
  # saw: benchmarks/figures/calibrate_confidence-832-*.json (docs/EVALUATION.md). Fitted
  # before the dense edge trim (01a7f66); on the trimmed clouds every set is data it never
  # saw: with it, every object more than 10 cm off is flagged on all five sets
  # (eval_workflow-*-5606e28.json, and with the cloud's fit measured to the CAD's surface,
  # eval_workflow-*-7a4d560.json).
  # Calibrated for refine_pose.icp: true. With ICP off the flag is not to be relied on (at
  # 5606e28 it caught 0 of 5 hard objects more than 10 cm off on seeds 5-9, 3 of 3 on 10-14).
  confidence:
    weights:
      # Robust std of the depths of the inlier hypotheses (m per m).
      depth_spread: 0.0
      # |depth after ICP - depth of the monocular poses alone| (m per m).
      icp_depth_change: 0.37
      # Frame-bootstrap std of the scale times its lever on the depth (m per m).
      scale_depth_sigma: 0.0
      # RMS of the floor plane's inliers (m per m).
      plane_rmse: 0.0
      # Fraction of the 12 sectors around the object without floor points (m per unit).
      floor_gap: 0.05
      # Fraction of object-cloud points farther than support_tol_m from the posed CAD.
      cloud_unexplained: 0.0083
      # That fraction over the upper half of the cloud's height above the floor, beyond 0.35,
      # after ICP (0 without ICP) (m per unit): near the base the segmentation takes in floor
      # and sediment that no pose explains. The distance is to the CAD's surface: a right pose
      # leaves at most 0.27 of the upper cloud unexplained on the fit's sets (hard 0-4, normal
      # 0-9), three of their six objects more than 10 cm off 0.36-0.70 (ICP settled on part of
      # the cloud or beside it). Prior 10 cm per tenth.
      # Fitted when the distance was to 3000 surface samples, with a knee of one half; the
      # samples' spacing (2.7 cm on a drum) had added about 0.3 to a drum's share, less to
      # the smaller models'.
      cloud_mostly_unexplained: 0.91
      # Fraction of the posed CAD above the floor with no cloud point near it.
      cad_unseen: 0.0
      # That fraction beyond 0.7, after ICP (0 without ICP) (m per unit): a flyby sees the
      # near side and the top, 0.12-0.65 of the CAD unseen on the 28 synthetic objects within
      # 5 cm of the truth; more is a CAD held up in the water where the cameras saw none, as
      # when a deeply buried object's visible part is taken for a whole one on the floor (0.79
      # unseen, 55 cm off, on a hard mousetrap). Its prior, 10 cm per tenth: held, not fitted
      # (no object of the fit set had more than 0.711 of its CAD unseen).
      cad_mostly_unseen: 1.0
      # Fractions of the scale inliers left out of the rotation average, and of the
      # hypotheses left out of the scale.
      rotation_outliers: 0.0
      scale_outliers: 0.064
      # |object size in the cloud / CAD size - 1| (m per unit). With the size correction the
      # depth is read at the object's own size, so the mismatch no longer moves it by its
      # lever (10 % of the visible height per 10 %); what stays is the risk that the
      # similarity slid: prior 1 cm per 10 %.
      size_mismatch: 0.011
      # 1 - median IoU of the final pose's silhouette (the CAD above the floor) with the masks:
      # recorded, no weight (the masks' own error is in it).
      silhouette_miss: 0.0
      # That IoU's shortfall below 0.65 (m per unit): objects within 5 cm of the truth on hard
      # dives reached 0.67-0.85, those more than 10 cm off 0.56-0.63. Where the IoU is above
      # 0.65 and ICP's move raised it over the monocular poses' by 0.1 or more, the
      # icp_depth_change term above counts for nothing (poseidon.aggregate.confidence). Prior
      # 10 cm per tenth.
      silhouette_poor: 0.85
      # Height of the posed CAD above the floor over its widest horizontal extent there, beyond
      # 1.5 (m per unit): a slender object on end (a rocket nose down) shows a top taller than
      # anything that pins its size, so a few per cent of size error on its narrow width moves
      # its buried end by that much of its visible height; whole drums and depth charges on end
      # reach 1.4-1.6. Every upright mousetrap of the synthetic dives (1.9-3.0) came out 6-23
      # cm off when this was fitted; since the basin search (506b22a) the most slender ones
      # (2.4-3.2) are 1.1-4.4 cm off and those 5-11 cm off stand at 1.6-2.2, so this term now
      # flags right rockets too (docs/EVALUATION.md, "Hard 0-4 again"). Prior 10 cm per unit.
      upright_slender: 0.080
    threshold_m: 0.092
  # Random seed of the plane RANSAC and the bootstrap.
  seed: 0

# --- evaluate: scores against gt.json where an object has labels (paper section 4) ---
evaluate:
  # Compute VSD (renders depth maps; the slowest metric).
  vsd: true

# --- survey: the dive's burial table, regions, maps and QA pictures (paper section 5) ---
survey:
  # Objects closer than this (m, great circle) are in one region, and so is anything chained
  # to them (single linkage); the paper's centre and east regions of Figure 14.
  region_distance_m: 300.0
  # Groups with fewer objects are not regions (no circle, no regional statistics).
  min_region_objects: 2
  # Reference sediment accumulation rates (cm/yr) set beside the implied burial rates:
  # seven San Pedro Basin cores (Alexander and Lee 2009), as quoted in the paper.
  reference_rates_cm_yr: [0.07, 0.07, 0.10, 0.10, 0.14, 0.14, 0.59]
  map:
    # Colour scale of burial depth [min, max] in meters, shared by the labelled and predicted
    # panels; null: 0 to the deepest estimate or label of the dive.
    depth_limits_m: null
    # Matplotlib colour map of burial depth (PNG and HTML maps).
    colormap: viridis
    # Object ids are written beside the points when a dive has at most this many objects.
    label_objects: 30
    # Web tiles under the HTML map, loaded by the browser when it is online (a folium/xyzservices
    # name, e.g. OpenStreetMap or Esri.OceanBasemap); offline, or null: a blank background. The
    # page itself needs no internet (Leaflet is written into it).
    tiles: OpenStreetMap
    # Width in pixels of the QA picture embedded in each popup of the HTML map.
    thumbnail_px: 420
  qa:
    # Frames drawn per object, spread evenly over the registered frames.
    n_frames: 4
    # Width in pixels of each frame in the pictures.
    tile_width: 400
    # Spacing and half-width (m) of the grid that draws the seafloor plane.
    grid_step_m: 0.25
    grid_half_m: 1.5

# --- export: the dive's poses in the BOP challenge format (results/<dive>/bop/) ---
export:
  bop:
    # Write results/<dive>/bop/ for every dive: the final and the monocular top-1 poses as
    # BOP results, the CAD models and, where labelled, the ground truth (docs/CONTRACTS.md).
    enabled: true
    # METHOD of the results files METHOD_DATASET-test.csv and METHODmono_DATASET-test.csv
    # (letters and digits only; DATASET is the dive name's letters and digits).
    method: poseidon

# --- uncertainty: burial depth spread over random frame subsets (paper section 5.1) ---
uncertainty:
  # Rerun scale, refine_pose and burial on random subsets of each object's frames and
  # report the standard deviation of burial depth (off by default: n_subsets times the cost).
  enabled: false
  # Number of subsets (the paper used n = 6).
  n_subsets: 6
  # Fraction of the registered frames in each subset (at least 3 frames).
  fraction: 0.7
  # Random seed of the subsets.
  seed: 0

# The synthetic sample dive, regenerated by `snakemake --cores 1 sample_dive`
# (delete the folder first). Deterministic by seed.
sample_dive:
  # Where the dive is written (the folder listed under `dives` above).
  out: resources/sample_dive
  # Random seed: the same seed gives the same files.
  seed: 7
  # Number of objects in the dive.
  objects: 3
  # easy (clear water, shallow burial), normal, or hard (murky, munitions buried to the fins).
  difficulty: normal
  # Frames per clip; null draws 30 to 60 per object.
  frames: 36
  # Frame size in pixels.
  width: 960
  height: 540
  # CAD models to draw from (null: all of the registry).
  models: [barrel, depth_charge]
  # Cameras: rov (wide-angle, 0.42-1.1 x the width, with radial distortion, as the difficulty
  # draws them), wide (the same focal lengths, no distortion) or pinhole (0.6-1.1 x the width,
  # no distortion: the dives made before lenses were drawn).
  lens: rov
