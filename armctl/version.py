"""The version of armctl (a leaf module: the library imports it from here, not from the root
package, whose lazy attributes import the library)."""

__version__ = "0.1.0"
