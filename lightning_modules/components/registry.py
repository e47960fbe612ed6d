"""The components picked by name from the network config (as Occupancy Networks' `decoder_dict`).

DECODER_INPUTS: what the decoder reads of a query point, `network.decoder.inputs.<name>` (a section, or null:
not used). Each is an nn.Module with `needs_handles`, `out_dim(in_dim)`, `forward(xyz, handles)` and
`from_config(section, network_config)`; the decoder applies the ones a config names in this dict's order.

HANDLE_ENCODER_WRAPPERS: what wraps the handle encoder's reading, `network.handle_encoder.wrappers.<name>`.
Each is an nn.Module whose `forward(samples, inner)` returns handles `(B, k, 3)` from samples `(B, N, 4)` and
`inner`, the reading it wraps (samples -> handles), with `from_config(section, network_config)`; the first
entry wraps the encoder's own reading, each next one the wrapped reading before it.

A new component is a new module and one entry here, with its config section beside the others
(lightning_modules/network_config.py).
"""

from lightning_modules.components.centroid_frame import CentroidFrame
from lightning_modules.components.fourier_features import FourierFeatures
from lightning_modules.components.local_handle_refiner import LocalHandleRefiner
from lightning_modules.components.query_warp import QueryWarp

DECODER_INPUTS = {"warp": QueryWarp, "fourier": FourierFeatures}
HANDLE_ENCODER_WRAPPERS = {"centroid_frame": CentroidFrame, "refiner": LocalHandleRefiner}
