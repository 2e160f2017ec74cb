# diver_follow reference amplitude spectrum (DC removed), for the Bhattacharyya score.
# freqs_hz: bin frequencies (Hz); amplitude: mean amplitude per bin.
# SYNTHETIC: not from real footage. Built by build_reference() from the frames of
# test/test_spectra.py::reference_frames(): a textured elliptical patch at the centre
# of a 384x288 smooth random background, its brightness and shape oscillating with a
# kick swept linearly from 1.0 to 2.0 Hz over 12 s at 10 fps; the stationary operator's
# amplitude spectrum averaged over the ROI around the patch with the default detector
# config. Replace it with `diver-follow reference` on real footage of a diver.
freqs_hz: [0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 3.5, 4.0, 4.5, 5.0]
amplitude: [3.314065, 8.023686, 15.61685, 8.83257, 3.631749, 2.388442, 1.862054, 1.589306, 1.451293,
  0.695183]
meta:
  synthetic: true
  source: test/test_spectra.py::reference_frames
  image_size: [384, 288]
  fps: 10.0
  seconds: 12.0
  roi: [152.0, 119.0, 80, 50]
  window_s: 2.0
  decay_s: 2.0
