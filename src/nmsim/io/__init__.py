"""Input and output: result Datasets and NetCDF files."""

from nmsim.io.dataset import VARIABLE_META, read_netcdf, records_to_dataset, write_netcdf

__all__ = ["VARIABLE_META", "read_netcdf", "records_to_dataset", "write_netcdf"]
